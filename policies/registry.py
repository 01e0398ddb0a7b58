"""``policies.make(name, **options)``: every policy by name."""

from __future__ import annotations

from typing import Any

from .base import Policy


def _mi(**kw):
    from .mi import MIGradientPolicy

    return MIGradientPolicy(**kw)


def _two_stage(**kw):
    from .mi import TwoStagePolicy

    return TwoStagePolicy(**kw)


def _flocking(**kw):
    from .flocking import FlockingPolicy

    return FlockingPolicy(**kw)


def _random(**kw):
    from .random_policy import RandomPolicy

    return RandomPolicy(**kw)


def _require_rl(name: str) -> None:
    """An ``ImportError`` naming the extra when the learned agents' libraries are missing."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as e:
        raise ImportError(f'policy {name!r} needs PyTorch and Stable-Baselines3: pip install "slass[rl]" ({e})') from e


def _sb3(**kw):
    _require_rl("sb3")
    from .learned.policy import SB3Policy

    return SB3Policy(**kw)


def _learned(num_robots: int | None = None, **kw):
    _require_rl("learned")
    from .learned.names import recommended_agent
    from .learned.policy import SB3Policy

    if num_robots is None:
        raise ValueError("policy 'learned' needs num_robots=K: it loads the agent recommended for K")
    return SB3Policy(**{**recommended_agent(num_robots), **kw})


_REGISTRY = {
    "learned": _learned,
    "mi": _mi,
    "flocking": _flocking,
    "two-stage": _two_stage,
    "random": _random,
    "sb3": _sb3,
}


def available() -> list[str]:
    """Names accepted by :func:`make`."""
    return sorted(_REGISTRY)


def make(name: str, **options: Any) -> Policy:
    """Build the policy called ``name`` ("mi", "flocking", "two-stage", "random", "sb3", "learned").

    ``make("learned", num_robots=K)`` is the shipped agent recommended for K
    (:func:`policies.learned.names.recommended_agent`); ``make("sb3", model=NAME)`` any agent.

    Unknown names raise ``ValueError`` listing the known ones; unknown options raise
    ``ValueError`` naming them.
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; available: {available()}")
    try:
        return _REGISTRY[name](**options)
    except TypeError as e:
        raise ValueError(f"bad options for policy {name!r}: {e}") from None
