"""Beliefs by name: ``SLASSConfig(belief=NAME)`` picks one, :func:`make_belief` builds it.

A third belief is added with :func:`register_belief` (the config then accepts its name),
without touching the core or the envs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike

from ..model.config import BELIEF_NAMES, SLASSConfig
from .base import ParticleBelief
from .looped import LoopedBatch
from .rbpf import RBPF
from .two_stage import TwoStageFilter

if TYPE_CHECKING:
    from .base import Belief
    from .batch import BatchedParticleBelief

_BELIEFS: dict[str, type] = {}


def register_belief(name: str, cls: type) -> None:
    """Make ``cls`` (a :class:`ParticleBelief`, or any class with its constructor and the
    :class:`~slass_env.belief.base.Belief` interface) the belief called ``name``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    if not isinstance(cls, type):
        raise ValueError(f"cls must be a class, got {cls!r}")
    _BELIEFS[name] = cls
    BELIEF_NAMES.add(name)


def belief_class(name: str) -> type:
    """The class registered as ``name`` (``ValueError`` naming the field ``belief`` otherwise)."""
    if name not in _BELIEFS:
        raise ValueError(f"belief must be one of {sorted(_BELIEFS)}, got {name!r}")
    return _BELIEFS[name]


def make_belief(
    config: SLASSConfig, rng: np.random.Generator | int | None = None, *, robot_starts: ArrayLike | None = None
) -> Belief:
    """The belief chosen by ``config.belief``, its robot particles on ``robot_starts``."""
    return belief_class(config.belief)(config, rng, robot_starts=robot_starts)


def batched_belief_class(name: str) -> Callable[..., BatchedParticleBelief | LoopedBatch]:
    """What both environments run for belief ``name``: its ``batched_class`` (a
    :class:`~slass_env.belief.batch.BatchedParticleBelief`), or, for a class without one,
    :class:`~slass_env.belief.looped.LoopedBatch` of it (one instance per env)."""
    cls = belief_class(name)
    batched = getattr(cls, "batched_class", None)
    return batched if batched is not None else functools.partial(LoopedBatch, cls)


def belief_view(name: str, batch: BatchedParticleBelief | LoopedBatch, index: int, readonly: bool = False) -> Belief:
    """Env ``index`` of a batch made by :func:`batched_belief_class` as a single-env belief;
    ``readonly``: one that changes nothing in the batch. (A registered belief without a batched
    form runs as one object per env, which is returned as it is: its class decides what it
    lets a caller change.)"""
    cls = belief_class(name)
    if isinstance(batch, LoopedBatch):
        return batch.beliefs[index]
    return cast(type[ParticleBelief], cls).view(batch, index, readonly=readonly)


def available_beliefs() -> list[str]:
    return sorted(_BELIEFS)


register_belief("rbpf", RBPF)
register_belief("two_stage", TwoStageFilter)

__all__ = [
    "ParticleBelief",
    "available_beliefs",
    "batched_belief_class",
    "belief_class",
    "belief_view",
    "make_belief",
    "register_belief",
]
