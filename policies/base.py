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
from typing import Any

import numpy as np

from slass_env.config import SLASSConfig


@dataclass(frozen=True)
class Decision:
    """What a policy may read at one decision.

    observation: the centralised (Gymnasium) observation vector, float32.
    agent_observations: the per-robot (PettingZoo) observation vectors.
    belief: the filter (:class:`slass_env.RBPF` or :class:`slass_env.TwoStageFilter`).
    stopped: (K,) bool, robots that have stopped within the stop radius.
    cycle: control cycle index n (0 at the first decision).
    config: the episode's :class:`SLASSConfig`.
    """

    observation: np.ndarray
    agent_observations: tuple
    belief: Any
    stopped: np.ndarray
    cycle: int
    config: SLASSConfig


class Policy(ABC):
    """Base class: ``reset`` once per episode, then ``act`` once per cycle."""

    #: name in the registry (:func:`policies.make`)
    name: str = "policy"
    #: the belief the policy needs: ``"rbpf"`` or ``"two_stage"``
    estimator: str = "rbpf"

    def reset(self, config: SLASSConfig, seed: int | None = None) -> None:
        """Start an episode of ``config``; ``seed`` seeds the policy's own randomness."""
        self.config = config
        self.rng = np.random.default_rng(seed)

    @abstractmethod
    def act(self, decision: Decision) -> np.ndarray:
        """Directions (K, 2), one per robot (zero rows for stopped robots)."""

    def describe(self) -> dict:
        """Options that identify the policy in result files."""
        return {"name": self.name}
