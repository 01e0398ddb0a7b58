"""The range measurement model of the paper, eq. (1)-(2), as one value object.

Equation numbers refer to Xu, Zhang, Chen, "RF-Based Simultaneous Localization and
Source Seeking for Multi-Robot Systems" (see ``docs/model.md``).

A range between two nodes at true distance r is z ~ N(alpha0 + alpha r, r sigma_z^2)
(eq. 1). The variance vanishes as r -> 0, which makes the density singular for a robot
sitting on the source; it is floored: ``var = max(r sigma_z2, variance_floor)``
(default 0.01 m^2, the variance of a range of 0.1 m). :class:`RangeModel` carries the
four numbers together, so the world, the filters and the MI objective all read the
same model; :attr:`slass_env.SLASSConfig.range_model` builds it from the config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import distances, pair_indices

LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class RangeModel:
    """z ~ N(alpha0 + alpha r, max(r sigma_z2, variance_floor)) (eq. 1).

    alpha0: range bias (m); alpha: range gain (> 0); sigma_z2: range variance per metre
    of distance (m); variance_floor: smallest variance (m^2), used where r -> 0.
    """

    alpha0: float = 0.0
    alpha: float = 1.0
    sigma_z2: float = 0.1
    variance_floor: float = 0.01

    def __post_init__(self) -> None:
        for name in ("alpha0", "alpha", "sigma_z2", "variance_floor"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.alpha <= 0:
            raise ValueError(f"alpha must be > 0 (ranges grow with distance), got {self.alpha!r}")
        for name in ("sigma_z2", "variance_floor"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")

    def mean_variance(self, r: np.ndarray | np.floating) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance of a range given the true distance ``r`` (eq. 1)."""
        return self.alpha0 + self.alpha * r, np.maximum(r * self.sigma_z2, self.variance_floor)

    def log_likelihood(self, z: np.ndarray | float, r: np.ndarray) -> np.ndarray:
        """log N(z; alpha0 + alpha r, max(r sigma_z^2, floor)) elementwise, broadcasting z and r.

        A negative ``z`` is a legitimate sample of the model near r = 0 and is evaluated as is.
        """
        mean, var = self.mean_variance(r)
        resid = z - mean
        return -0.5 * (LOG_2PI + np.log(var) + resid * resid / var)

    def sample(self, r: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One range per true distance in ``r`` (eq. 1), independently (eq. 2)."""
        mean, var = self.mean_variance(np.asarray(r, dtype=float))
        return mean + np.sqrt(var) * rng.standard_normal(np.shape(mean))


def measure(
    robot_positions: np.ndarray, source_position: np.ndarray, model: RangeModel, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """All K + K(K-1)/2 ranges of one cycle (eq. 2) from the true positions.

    Returns ``(source_ranges (K,), robot_ranges (K(K-1)/2,))``, the robot ranges in
    :func:`~slass_env.model.geometry.pair_indices` order. The source ranges are drawn
    first, then the pair ranges.
    """
    k1, k2 = pair_indices(robot_positions.shape[0])
    r_src = distances(robot_positions, source_position[None, :])
    r_rr = distances(robot_positions[k1], robot_positions[k2])
    return model.sample(r_src, rng), model.sample(r_rr, rng)
