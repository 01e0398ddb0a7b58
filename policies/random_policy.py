"""A uniformly random heading per robot, from the policy's own seeded generator."""

from __future__ import annotations

import numpy as np

from .base import Decision, Policy


class RandomPolicy(Policy):
    """Independent uniform headings; stopped robots get zero. No collision projection."""

    name = "random"
    requires_belief = "rbpf"

    def _act(self, decision: Decision) -> np.ndarray:
        k = decision.config.num_robots
        theta = self.rng.uniform(0.0, 2.0 * np.pi, size=k)
        directions = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        directions[decision.stopped] = 0.0
        return directions
