"""One interface for scripted and learned policies.

A policy sees, at each control cycle, a :class:`Decision`: the Gymnasium observation, the
belief object and the stopped flags (what the paper's central robot knows), never the
ground truth. It returns one direction per robot, ``(K, 2)``; the environment turns
directions into unit-norm controls. So one loop (:func:`policies.run_episode`) runs any
policy on the same seeded episode.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from slass_env.belief.base import Belief
from slass_env.model.config import SLASSConfig


@dataclass(frozen=True)
class Decision:
    """What a policy may read at one decision.

    observation: the centralised (Gymnasium) observation vector, float32.
    agent_observations: the per-robot (PettingZoo) observation vectors.
    belief: the belief (:class:`slass_env.Belief`: the RBPF or the two-stage filter).
    stopped: (K,) bool, robots that have stopped for good (by the config's ``stop_rule``:
        within the stop radius, or the belief's stop probability reached ``stop_confidence``).
    cycle: control cycle index n (0 at the first decision).
    config: the episode's :class:`SLASSConfig`.

    The belief's estimates, as the observations are built from them (read from ``belief`` at
    the first use and kept; :meth:`from_env` reads them when it makes the decision, so that a
    policy's timed decision does not compute again what the env computed for the
    observation; a decision made by hand, or by ``dataclasses.replace``, reads them from its
    belief when a policy first asks):

    robot_estimate: ``(mean (K, 2), cov (K, 2, 2))`` of the robot positions
        (:meth:`Belief.robot_estimate`, bit for bit).
    source_estimate: ``(mean (2,), cov (2, 2))`` of the source position.
    """

    observation: np.ndarray
    agent_observations: tuple
    belief: Belief
    stopped: np.ndarray
    cycle: int
    config: SLASSConfig

    def __post_init__(self) -> None:
        """``stopped`` must be K flags (bool, or 0 / 1) for the config's K robots: an int array
        taken as flags would make ``~stopped`` true for a stopped robot (``~1 == -2``) and move it."""
        if not isinstance(self.config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig, got {type(self.config).__name__}")
        stopped, k = self.stopped, self.config.num_robots
        if stopped.__class__ is np.ndarray and stopped.dtype == np.bool_ and stopped.shape == (k,):
            return  # the env's own flags (Decision.from_env): nothing to convert
        flags = np.asarray(stopped)
        if flags.shape != (k,):
            raise ValueError(f"stopped must be {k} flags, one per robot (config.num_robots), got shape {flags.shape}")
        if flags.dtype != np.bool_:
            if flags.dtype.kind not in "biuf" or not np.all((flags == 0) | (flags == 1)):
                raise ValueError(f"stopped must be bool flags (or 0 / 1), got {stopped!r}")
            flags = flags.astype(bool)
        object.__setattr__(self, "stopped", flags)

    @cached_property
    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The belief's robot estimate (mean (K, 2), cov (K, 2, 2)), read once."""
        mean, cov = self.belief.robot_estimate()
        return mean, cov

    @cached_property
    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The belief's source estimate (mean (2,), cov (2, 2)), read once."""
        mean, cov = self.belief.source_estimate()
        return mean, cov

    @classmethod
    def from_env(cls, env: Any, observation: np.ndarray | None = None) -> Decision:
        """The decision of the current cycle of a ``SLASS-v0`` env (wrapped or not).

        ``observation`` defaults to the env's current centralised observation. In a user's
        own loop::

            policy = policies.make("mi"); policy.reset(env.unwrapped.config, seed=0)
            obs, info = env.reset(seed=0)
            while True:
                action = policy.act(Decision.from_env(env, obs)).reshape(-1)
                obs, reward, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break

        (``policy.act`` also resets the policy on its first call if ``reset`` was not called.)
        """
        base = getattr(env, "unwrapped", env)
        core = getattr(base, "core", None)
        if core is None or core.world is None:
            raise ValueError("env must be a SLASS environment after reset()")
        obs = core.centralised_observation() if observation is None else np.asarray(observation, dtype=np.float32)
        decision = cls(
            observation=obs,
            agent_observations=tuple(core.agent_observations()),
            belief=core.belief,
            stopped=core.world.stopped.copy(),
            cycle=int(core.world.cycle),
            config=core.config,
        )
        decision.robot_estimate, decision.source_estimate  # noqa: B018 (read now: the belief of this cycle)
        return decision


class Policy(ABC):
    """Base class: ``reset`` once per episode, then ``act`` once per cycle."""

    #: name in the registry (:func:`policies.make`)
    name: str = "policy"
    #: the belief the policy reads (``SLASSConfig.belief``): ``"rbpf"``, ``"two_stage"``, or
    #: ``None`` for a policy that reads only the observation (any belief)
    requires_belief: str | None = "rbpf"
    #: the per-robot observation layout the policy reads (``SLASSConfig.agent_observation``),
    #: or ``None`` for a policy that does not read the per-robot observations
    requires_agent_observation: str | None = None

    def episode_config(self, config: SLASSConfig) -> SLASSConfig:
        """``config`` with the belief and the per-robot observation this policy reads
        (neither changes the world: every policy meets the same trial)."""
        changes = {}
        if self.requires_belief is not None and config.belief != self.requires_belief:
            changes["belief"] = self.requires_belief
        need = self.requires_agent_observation
        if need is not None and config.agent_observation != need:
            changes["agent_observation"] = need
        return config.replace(**changes) if changes else config

    def reset(self, config: SLASSConfig, seed: int | None = None) -> None:
        """Start an episode of ``config``; ``seed`` seeds the policy's own randomness."""
        self.check(config)
        self.config = config
        self.rng = np.random.default_rng(seed)
        self._last_cycle = 0

    def check(self, config: SLASSConfig) -> None:
        """``ValueError`` if the policy cannot run episodes of ``config`` (a scripted policy
        on another belief than it reads, a learned agent trained for another K); called by
        :meth:`reset` and, before any trial runs, by ``slass run`` and ``slass compare``."""
        if self.requires_belief is not None and config.belief != self.requires_belief:
            raise ValueError(
                f"belief: policy {self.name!r} reads the {self.requires_belief!r} belief, but the episode's config "
                f"has belief={config.belief!r}; make the env with belief={self.requires_belief!r}"
            )
        need = self.requires_agent_observation
        if need is not None and config.agent_observation != need:
            raise ValueError(
                f"agent_observation: policy {self.name!r} reads the {need!r} per-robot observation, but the "
                f"episode's config has agent_observation={config.agent_observation!r} (see Policy.episode_config)"
            )

    def act(self, decision: Decision) -> np.ndarray:
        """Directions (K, 2), one per robot (zero rows for stopped robots).

        A policy that was not reset for this episode (never, for another config, or a
        decision whose cycle went back) is reset first, with seed 0, so that the same
        episode gives the same decisions; call :meth:`reset` to choose the seed.
        """
        config = getattr(self, "config", None)
        if (config is not decision.config and config != decision.config) or decision.cycle < getattr(
            self, "_last_cycle", 0
        ):
            self.reset(decision.config, seed=0)
        self._last_cycle = decision.cycle
        return self._act(decision)

    @abstractmethod
    def _act(self, decision: Decision) -> np.ndarray:
        """The policy's decision (the config is the one it was reset for)."""

    def describe(self) -> dict:
        """Options that identify the policy in result files."""
        return {"name": self.name}
