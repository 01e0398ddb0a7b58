"""Floor 0, the model: the paper's world as pure numpy (no gymnasium, no filter).

:class:`SLASSConfig` (every parameter), :class:`RangeModel` (eq. 1-2), the motion model
(eq. 3-5), the :class:`Scenario` of an episode and the ground-truth :class:`World`.
"""

from .config import SLASSConfig, UnknownFieldError, default_particles
from .episode import draw_scenario
from .geometry import distances, num_pairs, pair_indices
from .motion import motion_step, unit_controls
from .range_model import RangeModel, measure
from .scenario import Scenario, default_starts
from .world import World

__all__ = [
    "UnknownFieldError",
    "SLASSConfig",
    "RangeModel",
    "Scenario",
    "World",
    "default_particles",
    "default_starts",
    "distances",
    "draw_scenario",
    "measure",
    "motion_step",
    "num_pairs",
    "pair_indices",
    "unit_controls",
]
