"""A learned agent's compiled decision for one episode's config, as a closure
(:meth:`policies.learned.policy.SB3Policy._act` plans it once per config and reuses it): the
network on the observation (central) or on each robot's row (shared) in one kernel call, the
approach slots near the source, then the d_min projection of eq. (12) when its usual case
(nothing to project) does not hold."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from slass_env.model.config import SLASSConfig

from ..base import Decision
from ..projection import feasible_directions

if TYPE_CHECKING:
    from .policy import SB3Policy

#: A direction shorter than this is no move (the projection leaves the robot in place).
MIN_DIRECTION_NORM = 1e-8

_F32, _F64 = np.dtype(np.float32), np.dtype(np.float64)


class Plan(NamedTuple):
    """A compiled decision planned for one config object (:meth:`SB3Policy._act`; ``reset``
    and the options' setters clear it): ``decide(decision)`` and the kernel that decides."""

    config: SLASSConfig
    decide: Callable[[Decision], np.ndarray]
    kernel: object


def team_decision(
    policy: SB3Policy,
    k: int,
    shared: bool,
    projection: tuple | None,
    approach: bool,
    directions: Callable[..., np.ndarray],
    decision_of: Callable[..., tuple],
) -> Callable[[Decision], np.ndarray]:
    """The NumPy path of :meth:`SB3Policy._act` for a team in compiled calls, as a closure:
    ``directions(x, stopped)`` the network's (K, 2) directions (stopped robots zero),
    ``decision_of(x, stopped, robots, *projection)`` ``(directions, done)`` with the d_min
    projection's usual case (the compiled kernels). A central agent
    reads the observation, a shared one the (K, D) per-robot observations."""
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
            slots = policy._slots(decision)
            if slots is not None:  # the kernel's directions, the slots, then the projection proper
                return policy._finish(decision, directions(x, stopped), slots)
        if projection is None:
            return directions(x, stopped)
        robots = decision.robot_estimate[0]  # any layout: numba's dispatcher picks the kernel's version
        if robots.__class__ is not ndarray or robots.dtype is not _F64:
            robots = np.asarray(robots, dtype=float)
        out, done = decision_of(x, stopped, robots, *projection)
        if not done:  # the controls need the projection proper
            moving = ~stopped & (np.linalg.norm(out, axis=1) > MIN_DIRECTION_NORM)
            out, done = feasible_directions(robots, out, moving, *projection[:3])
        policy.last_feasible = done
        return out

    return decide
