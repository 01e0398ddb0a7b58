"""A learned agent's compiled decision for one episode's config, as a closure
(:meth:`policies.learned.policy.SB3Policy._act` plans it once per config and reuses it): the
network on the observation (central) or on each robot's row (shared) in one kernel call, the
approach slots near the source, then the d_min projection of eq. (12) when its usual case
(nothing to project) does not hold."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from slass_env.model.config import SLASSConfig

from ..approach import approach_directions, near_the_zone
from ..base import Decision
from ..projection import feasible_directions

#: A direction shorter than this is no move (the projection leaves the robot in place).
MIN_DIRECTION_NORM = 1e-8

_F32, _F64 = np.dtype(np.float32), np.dtype(np.float64)


class Plan(NamedTuple):
    """A compiled decision planned for one config object (:meth:`policies.learned.policy.SB3Policy._act`; ``reset``
    and the options' setters clear it): ``decide(decision)`` and the kernel that decides."""

    config: SLASSConfig
    decide: Callable[[Decision], np.ndarray]
    kernel: object


def approach_slots(decision: Decision) -> tuple | None:
    """(robot estimates, source estimate, its spread) when a moving robot may be in the
    approach zone (:func:`policies.approach.near_the_zone`), else None: the slots cost
    only near the source (and the robot estimates only once the source is known well)."""
    cfg = decision.config
    source, source_cov = decision.source_estimate
    spread = math.sqrt(float(source_cov[0, 0]) + float(source_cov[1, 1]))  # sqrt(trace), np.trace's bits
    if not spread < cfg.d_min:
        return None
    robots = decision.robot_estimate[0]
    if near_the_zone(robots, source, spread, decision.stopped, cfg.stop_radius, cfg.d_min, cfg.step_length):
        return robots, source, spread
    return None


def finish(
    decision: Decision, directions: np.ndarray, slots: tuple | None, margin: float | None
) -> tuple[np.ndarray, bool | None]:
    """The network's ``directions (K, 2)`` (stopped robots zero): the robots in the approach
    zone head for their slots (``slots``: the estimates of :func:`approach_slots`), then, with a
    ``margin`` (m above d_min), the d_min projection of eq. (12). Returns the directions and
    whether the projection kept every pair apart (None without a projection)."""
    cfg = decision.config
    stopped = np.asarray(decision.stopped, dtype=bool)
    robots = None
    if slots is not None:  # policies.approach
        robots, source, spread = slots
        slot_dirs, in_zone = approach_directions(
            robots, source, spread, stopped, cfg.stop_radius, cfg.d_min, cfg.step_length
        )
        directions = np.where(in_zone[:, None], slot_dirs, directions)
    if margin is None:
        return directions, None
    moving = ~stopped & (np.linalg.norm(directions, axis=1) > MIN_DIRECTION_NORM)
    if robots is None:
        robots = decision.robot_estimate[0]
    return feasible_directions(robots, directions, moving, cfg.d_min, cfg.step_length, margin=margin)


def team_decision(
    report: Callable[[bool], None],
    k: int,
    shared: bool,
    projection: tuple | None,
    approach: bool,
    directions: Callable[..., np.ndarray],
    decision_of: Callable[..., tuple],
) -> Callable[[Decision], np.ndarray]:
    """The NumPy path of :meth:`policies.learned.policy.SB3Policy._act` for a team in compiled calls, as a closure:
    ``directions(x, stopped)`` the network's (K, 2) directions (stopped robots zero),
    ``decision_of(x, stopped, robots, *projection)`` ``(directions, done)`` with the d_min
    projection's usual case (the compiled kernels); ``report(feasible)`` hears whether the
    projection kept d_min. A central agent reads the observation, a shared one the (K, D)
    per-robot observations."""
    ndarray, f32 = np.ndarray, _F32

    def decide(decision: Decision) -> np.ndarray:
        if shared:
            x = np.array(decision.agent_observations)  # (K, D): a few microseconds less than np.stack
            if x.dtype is not f32 or x.ndim != 2:
                x = np.asarray(x, dtype=np.float32).reshape(k, -1)
        else:
            x = decision.observation
            if x.__class__ is not ndarray or x.dtype is not f32 or x.ndim != 1:
                x = np.asarray(x, dtype=np.float32).reshape(-1)
        stopped = decision.stopped  # a bool (K,) array (Decision checks it)
        if approach:
            slots = approach_slots(decision)
            if slots is not None:  # the kernel's directions, the slots, then the projection proper
                margin = None if projection is None else projection[2]
                out, feasible = finish(decision, directions(x, stopped), slots, margin)
                if feasible is not None:
                    report(feasible)
                return out
        if projection is None:
            return directions(x, stopped)
        robots = decision.robot_estimate[0]  # any layout: numba's dispatcher picks the kernel's version
        if robots.__class__ is not ndarray or robots.dtype is not _F64:
            robots = np.asarray(robots, dtype=float)
        out, done = decision_of(x, stopped, robots, *projection)
        if not done:  # the controls need the projection proper
            moving = ~stopped & (np.linalg.norm(out, axis=1) > MIN_DIRECTION_NORM)
            out, done = feasible_directions(robots, out, moving, *projection[:3])
        report(done)
        return out

    return decide
