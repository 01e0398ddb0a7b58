"""Floor 2, the task: one episode of world + belief + rewards (:class:`SLASSCore`) and the
observation vectors built from the belief (:class:`ObservationBuilder`)."""

from .core import SLASSCore, StepOutcome
from .observation import ObservationBuilder

__all__ = ["ObservationBuilder", "SLASSCore", "StepOutcome"]
