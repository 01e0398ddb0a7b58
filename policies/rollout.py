"""Run any policy for one seeded episode of the Gymnasium env and record what evaluation needs."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import gymnasium as gym
import numpy as np

from slass_env.envs.gym_env import SLASSEnv
from slass_env.model.config import SLASSConfig

from .base import Decision, Policy


@dataclass
class EpisodeRecord:
    """Per-cycle ground-truth metrics of one episode (row n = after cycle n; row 0 = start)."""

    seed: int
    config: SLASSConfig
    policy: dict
    source_position: np.ndarray | None = None  # the episode's true source (2,)
    true_positions: list = field(default_factory=list)  # (K, 2) per row
    estimated_positions: list = field(default_factory=list)
    source_estimates: list = field(default_factory=list)
    source_error: list = field(default_factory=list)
    distances: list = field(default_factory=list)  # (K,) per row
    min_separation: list = field(default_factory=list)
    decision_time: list = field(default_factory=list)  # seconds, per cycle (row 1 on)
    planned_feasible: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    success: bool = False
    cycles: int = 0
    filter_health: dict = field(default_factory=dict)
    safety_adjusted: int = 0  # robot-cycles whose control the safety filter changed (separation="chance")
    safety_held: int = 0  # robot-cycles it held in place

    def _record(self, env: gym.Env, info: dict) -> None:
        env = cast(SLASSEnv, env.unwrapped)
        self.true_positions.append(np.array(env.true_robot_positions))
        r_mean, _ = env.belief.robot_estimate()
        s_mean, _ = env.belief.source_estimate()
        self.estimated_positions.append(r_mean)
        self.source_estimates.append(s_mean)
        self.source_error.append(info["source_error"])
        self.distances.append(np.array(info["distances"]))
        self.min_separation.append(info["min_separation"])
        self.safety_adjusted += int(info["safety_adjusted"])
        self.safety_held += int(info["safety_held"])


def make_env(config: SLASSConfig, policy: Policy, render_mode: str | None = None) -> SLASSEnv:
    """The Gymnasium env of ``config`` with the belief and observation the policy reads."""
    return SLASSEnv(render_mode=render_mode, config=policy.episode_config(config))


#: (policy class, options, K) whose first decision this process has made, untimed: numba
#: compiles a kernel (or loads it from its cache) on its first call, seconds on a fresh
#: cache that are not the decision's cost
_FIRST_DECISIONS: set = set()


def _first_decision(policy: Policy, described: dict, decision: Decision, seed: int) -> None:
    """Once per process and kind of policy (its class and ``described`` options): one untimed
    decision, then the policy's reset again (a reset starts the episode afresh: the timed
    decisions are the same bit for bit)."""
    key = (type(policy), repr(sorted(described.items())), decision.config.num_robots)
    if key in _FIRST_DECISIONS:
        return
    policy.act(decision)
    policy.reset(decision.config, seed=seed)
    _FIRST_DECISIONS.add(key)


def run_episode(
    config: SLASSConfig,
    policy: Policy,
    seed: int,
    *,
    progress: Callable[[], object] | None = None,
    env: gym.Env | None = None,
) -> EpisodeRecord:
    """One episode of ``policy`` on ``config`` with world seed ``seed``.

    The env is seeded with ``seed`` (world, measurement and control noise, filter); the
    policy's own randomness with ``seed`` too, through an independent stream. ``progress``
    is an optional callable called once per cycle (a tqdm ``update``). The decision times
    leave out compilation: the first episode of a kind of policy in a process makes its
    first decision once untimed, then resets the policy (:func:`_first_decision`).
    """
    env = env if env is not None else make_env(config, policy)
    base = cast(SLASSEnv, env.unwrapped)  # a SLASS-v0 env, wrapped or not
    config = base.config
    obs, info = env.reset(seed=int(seed))
    policy_seed = np.random.SeedSequence([int(seed), 1]).generate_state(1)[0]
    policy.reset(config, seed=policy_seed)
    rec = EpisodeRecord(
        seed=int(seed),
        config=config,
        policy=policy.describe(),
        source_position=np.array(base.true_source_position),
    )
    rec._record(env, info)
    done = False
    while not done:
        decision = Decision.from_env(env, obs)
        if not rec.decision_time:
            _first_decision(policy, rec.policy, decision, policy_seed)
        t0 = time.perf_counter()
        directions = np.asarray(policy.act(decision), dtype=float)
        rec.decision_time.append(time.perf_counter() - t0)
        rec.planned_feasible.append(bool(getattr(policy, "last_feasible", True)))
        obs, reward, terminated, truncated, info = env.step(directions.reshape(-1))
        rec.rewards.append(reward)
        rec._record(env, info)
        done = terminated or truncated
        if progress is not None:
            progress()
    rec.success = bool(info["success"])
    rec.cycles = int(info["cycle"])
    rec.filter_health = base.belief.health.as_dict()
    env.close()
    return rec
