"""The motion model of the paper, eq. (3)-(5): unit-norm controls and control error."""

from __future__ import annotations

import numpy as np

#: A direction shorter than this means "stay": no move and no control error.
STAY_EPS = 1e-8


def unit_controls(directions: np.ndarray, step_length: float, eps: float = STAY_EPS) -> np.ndarray:
    """Controls ``c_k`` of norm ``step_length`` along each row of ``directions`` (..., K, 2).

    The paper normalises ||c_{n,k}|| = 1 (1 m per cycle). A direction of norm below
    ``eps`` gives c = 0: the robot stays where it is.
    """
    d = np.asarray(directions, dtype=float)
    norm = np.hypot(d[..., 0], d[..., 1])[..., None]  # no overflow for huge finite components
    safe = np.where(norm > eps, norm, 1.0)
    return np.where(norm > eps, d / safe * step_length, 0.0)


def motion_step(positions: np.ndarray, controls: np.ndarray, sigma_c2: float, rng: np.random.Generator) -> np.ndarray:
    """x_n = x_{n-1} + c_{n-1} + n_{n-1}, n ~ N(0, sigma_c^2 I) (eq. 3-4).

    ``positions`` is (..., K, 2) (the true robots, or robot particles), ``controls`` (K, 2).
    A robot whose control is exactly zero (a stopped robot) stays put without control
    error: E||n||^2 = 2 sigma_c^2 = 0.05 m^2 applies to robots that move.
    """
    moving = np.any(controls != 0.0, axis=-1)  # (K,)
    noise = rng.standard_normal(positions.shape) * np.sqrt(sigma_c2)
    noise *= moving[:, None]
    return positions + controls + noise
