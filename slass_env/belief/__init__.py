"""Floor 1, the belief: particle filters over the robots and the source (eq. 6-9).

One interface (:class:`Belief`), the paper's :class:`RBPF`, the two-stage benchmark
:class:`TwoStageFilter` (each the single-env view of its batched implementation,
:class:`BatchedRBPF`, :class:`BatchedTwoStage`: N envs' filters as arrays), a registry
(:func:`make_belief`, :func:`register_belief`) and the readable
:class:`~slass_env.belief.reference.ReferenceRBPF` that tests and benchmarks hold the fast
filter against. The hot loops are compiled (:mod:`~slass_env.belief.kernels`), each with
a readable numpy twin (:mod:`~slass_env.belief.kernels_numpy`).
"""

from .base import Belief, ParticleBelief
from .batch import BatchedParticleBelief
from .health import FilterHealth
from .rbpf import RBPF, BatchedRBPF
from .registry import available_beliefs, batched_belief_class, belief_class, make_belief, register_belief
from .two_stage import BatchedTwoStage, TwoStageFilter

__all__ = [
    "BatchedParticleBelief",
    "BatchedRBPF",
    "BatchedTwoStage",
    "Belief",
    "FilterHealth",
    "ParticleBelief",
    "RBPF",
    "TwoStageFilter",
    "available_beliefs",
    "batched_belief_class",
    "belief_class",
    "make_belief",
    "register_belief",
]
