"""The paper's information-theoretic controller (eq. 10-12, Algorithm 1, line 5), by job.

- :mod:`.objective`: the mutual information of eq. (10)-(11) and its gradient;
- :mod:`.selection`, :mod:`.draws`: the particles and draws the objective is evaluated on;
- :mod:`.kernel` (numba) and :mod:`.mixture` (its NumPy reference): the log-sum-exp terms;
- :mod:`.ascent`: the quasi-Newton ascent over the headings;
- :mod:`.decentralised`: each robot's own ascent on its own belief;
- :mod:`.policy`: :class:`MIGradientPolicy` and the two-stage benchmark.
"""

from .objective import mutual_information, mutual_information_and_gradient
from .policy import MIGradientPolicy, TwoStagePolicy

__all__ = ["MIGradientPolicy", "TwoStagePolicy", "mutual_information", "mutual_information_and_gradient"]
