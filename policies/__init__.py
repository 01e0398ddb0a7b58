"""Policies for SLASS: the paper's MI controller, its two benchmarks, random, and learned ones.

``policies.make(name, **options)`` builds any of them; :func:`run_episode` runs one on a
seeded episode. The objective of eq. (10)-(11) is :func:`mutual_information`.
"""

from .base import Decision, Policy
from .flocking import FlockingPolicy
from .mi.objective import mutual_information, mutual_information_and_gradient
from .random_policy import RandomPolicy
from .registry import available, make
from .rollout import EpisodeRecord, run_episode

__all__ = [
    "Decision",
    "Policy",
    "FlockingPolicy",
    "RandomPolicy",
    "MIGradientPolicy",
    "TwoStagePolicy",
    "mutual_information",
    "mutual_information_and_gradient",
    "make",
    "available",
    "run_episode",
    "EpisodeRecord",
]


def __getattr__(name):
    if name in ("MIGradientPolicy", "TwoStagePolicy"):
        from . import mi

        return getattr(mi, name)
    raise AttributeError(f"module 'policies' has no attribute {name!r}")
