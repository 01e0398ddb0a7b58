"""Floor 2, the task: episodes of world + belief + rewards for N envs at once
(:class:`BatchedCore`; :class:`SLASSCore` is one env of it) and the observation vectors
built from the belief (:class:`ObservationBuilder`)."""

from .batched_core import BatchedCore, BatchedOutcome
from .core import SLASSCore, StepOutcome, env_info
from .observation import ObservationBuilder

__all__ = ["BatchedCore", "BatchedOutcome", "ObservationBuilder", "SLASSCore", "StepOutcome", "env_info"]
