"""Floor 1, the belief: particle filters over the robots and the source (eq. 6-9).

One interface (:class:`Belief`), the paper's :class:`RBPF`, the two-stage benchmark
:class:`TwoStageFilter`, a registry (:func:`make_belief`, :func:`register_belief`) and the
readable :class:`~slass_env.belief.reference.ReferenceRBPF` that tests and benchmarks
hold the fast filter against.
"""

from .base import Belief, ParticleBelief
from .health import FilterHealth
from .rbpf import RBPF
from .registry import available_beliefs, belief_class, make_belief, register_belief
from .two_stage import TwoStageFilter

__all__ = [
    "Belief",
    "FilterHealth",
    "ParticleBelief",
    "RBPF",
    "TwoStageFilter",
    "available_beliefs",
    "belief_class",
    "make_belief",
    "register_belief",
]
