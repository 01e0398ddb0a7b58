"""The flocking benchmark (section IV): every robot heads straight for the estimated source."""

from __future__ import annotations

import numpy as np

from .base import Decision, Policy
from .options import real_option
from .projection import feasible_directions


class FlockingPolicy(Policy):
    """Each robot steps toward the RBPF's source estimate, then the d_min projection (eq. 12)
    with the MI policy's planning margin (``separation_margin``, 1 m).

    The paper's text says the benchmark "maximizes" sum_k ||x_{N+1,k} - x_{N+1,0}||; that
    is a typo: the flock approaches the estimate, i.e. minimises that sum, which for unit
    steps means heading straight at the estimate. Same RBPF as the proposed scheme.
    """

    name = "flocking"
    requires_belief = "rbpf"

    def __init__(self, separation_margin: float = 1.0) -> None:
        self.separation_margin = real_option("separation_margin", separation_margin, 0.0)
        self.last_feasible = True

    def describe(self) -> dict:
        return {"name": self.name, "separation_margin": self.separation_margin}

    def _act(self, decision: Decision) -> np.ndarray:
        cfg = decision.config
        robots, _ = decision.robot_estimate
        source, _ = decision.source_estimate
        directions, self.last_feasible = feasible_directions(
            robots, source[None, :] - robots, ~decision.stopped, cfg.d_min, cfg.step_length, self.separation_margin
        )
        return directions
