"""The deterministic action of a Stable-Baselines3 MLP actor in NumPy: the readable reference of
the compiled kernel (:mod:`policies.learned.kernel`) and the path an agent takes with
``SB3Policy(kernel=False)``.

:meth:`NumpyMLP.from_policy` copies the torch weights of a PPO/A2C or SAC actor (float32) and
gives ``None`` for anything that is not a plain MLP (then the policy calls SB3's ``predict``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .kernel import PackedMLP


class NumpyMLP:
    """The deterministic action of an SB3 MLP actor, as NumPy matrix products."""

    def __init__(
        self, layers: list, squash: bool, low: np.ndarray, high: np.ndarray, pre: Callable | None = None
    ) -> None:
        self.pre = pre  # the features extractor's numpy_forward (None: flatten)
        self.layers = layers  # [(W (in, out), b) | "tanh" | "relu"]
        self.squash = squash
        self.low, self.high = low, high

    def packed(self) -> PackedMLP | None:
        """These layers as one numba kernel for one flat observation (:class:`policies.learned.kernel.PackedMLP`,
        this class its reference); None with a features extractor or layers it does not pack."""
        if self.pre is not None:
            return None
        return PackedMLP.from_layers(self.layers, self.squash, self.low, self.high)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        x = x.reshape(len(x), -1) if self.pre is None else self.pre(x)
        for layer in self.layers:
            if layer == "tanh":
                x = np.tanh(x)
            elif layer == "relu":
                x = np.maximum(x, 0.0)
            else:
                w, b = layer
                x = x @ w + b
        if self.squash:  # SAC: tanh-squashed, then rescaled from [-1, 1] to the bounds
            x = self.low + 0.5 * (np.tanh(x) + 1.0) * (self.high - self.low)
        return np.clip(x, self.low, self.high)

    @staticmethod
    def from_policy(policy: Any) -> NumpyMLP | None:
        """The NumPy map of an SB3 policy's deterministic action; None if it is not a plain MLP."""
        import torch.nn as nn
        from stable_baselines3.common.torch_layers import FlattenExtractor

        def pre_of(extractor):
            """(ok, numpy map): flatten, or an extractor's own ``numpy_forward``."""
            if isinstance(extractor, FlattenExtractor):
                return True, None
            fn = getattr(extractor, "numpy_forward", None)
            return (fn is not None), fn

        def convert(modules) -> list | None:
            out: list[Any] = []  # (weights, bias) per layer, an activation's name between
            for m in modules:
                if isinstance(m, nn.Linear):
                    out.append(
                        (
                            m.weight.detach().cpu().numpy().T.astype(np.float32).copy(),
                            m.bias.detach().cpu().numpy().astype(np.float32).copy(),
                        )
                    )
                elif isinstance(m, nn.Tanh):
                    out.append("tanh")
                elif isinstance(m, nn.ReLU):
                    out.append("relu")
                elif isinstance(m, (nn.Identity, nn.Flatten)):
                    continue
                elif isinstance(m, nn.Sequential):
                    sub = convert(list(m))
                    if sub is None:
                        return None
                    out += sub
                else:
                    return None
            return out

        low = policy.action_space.low.astype(np.float32)
        high = policy.action_space.high.astype(np.float32)
        try:
            if hasattr(getattr(policy, "actor", None), "mu"):  # SAC: latent_pi -> mu -> tanh squash
                actor = policy.actor
                ok, pre = pre_of(actor.features_extractor)
                if not ok or getattr(actor, "use_sde", False):
                    return None
                layers = convert([actor.latent_pi, actor.mu])
                return None if layers is None else NumpyMLP(layers, True, low, high, pre)
            if hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO / A2C
                ok, pre = pre_of(policy.pi_features_extractor)
                if not ok or getattr(policy, "use_sde", False) or getattr(policy, "squash_output", False):
                    return None
                layers = convert([policy.mlp_extractor.policy_net, policy.action_net])
                return None if layers is None else NumpyMLP(layers, False, low, high, pre)
        except AttributeError:
            return None
        return None


def sample_observations(space: Any, n: int) -> np.ndarray:
    """``n`` observations drawn uniformly within ``space``'s bounds (clipped to [-3, 3]), from a
    generator of fixed seed: the check that a copied network acts as the torch one."""
    low, high = np.maximum(space.low, -3.0), np.minimum(space.high, 3.0)
    return np.random.default_rng(0).uniform(low, high, size=(n, *space.shape)).astype(np.float32)
