"""Feature extractors for the policy networks (saved by reference in the model zips).

The observation normalises lengths by L = 75 m, so the last 10-20 m of the approach to
the source are source-relative entries of 0.1-0.3: a tanh MLP resolves them poorly, and
agents trained on the raw vector head well toward the estimate from afar but wander within
~30 m of it. :class:`MagnifiedObs` adds, for every entry x, the soft sign
``x / (|x| + eps)`` (eps = 0.02, i.e. 1.5 m for a length), which keeps small entries'
signs and ratios legible. It is elementwise and knows nothing of the observation layout.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class MagnifiedObs(BaseFeaturesExtractor):
    """Features ``concat(x, x / (|x| + eps))`` of a flat Box observation ``x``."""

    def __init__(self, observation_space: gym.spaces.Box, eps: float = 0.02):
        n = int(np.prod(observation_space.shape))
        super().__init__(observation_space, features_dim=2 * n)
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps!r}")
        self.eps = float(eps)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        x = th.flatten(observations, start_dim=1)
        return th.cat([x, x / (x.abs() + self.eps)], dim=1)

    def numpy_forward(self, x: np.ndarray) -> np.ndarray:
        """The same map in NumPy (used by :class:`policies.sb3_policy.SB3Policy`'s fast path)."""
        x = np.asarray(x, dtype=np.float32).reshape(len(x), -1)
        return np.concatenate([x, x / (np.abs(x) + np.float32(self.eps))], axis=1)
