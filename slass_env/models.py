"""Measurement and motion models of the paper, as plain numpy functions.

Equation numbers refer to Xu, Zhang, Chen, "RF-Based Simultaneous Localization and
Source Seeking for Multi-Robot Systems" (``shared/paper/slass-paper.tex``).

Nothing here imports gymnasium: the functions work on arrays and a
``numpy.random.Generator`` and are shared by the simulator, the filters and the
controllers.
"""

from __future__ import annotations

import numpy as np

LOG_2PI = float(np.log(2.0 * np.pi))


def pair_indices(num_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Robot pairs ``(k1, k2)``, ``k1 < k2``, in the paper's order (0,1), (0,2), ..., (1,2), ...

    This is the order of the inter-robot ranges in z_n (eq. 2) everywhere in the package.
    """
    k1, k2 = np.triu_indices(num_robots, k=1)
    return k1.astype(np.intp), k2.astype(np.intp)


def num_pairs(num_robots: int) -> int:
    """K(K-1)/2, the number of inter-robot ranges per cycle."""
    return num_robots * (num_robots - 1) // 2


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``||a - b||`` over the last axis (size 2), broadcasting the rest.

    Works coordinate by coordinate, so the broadcast temporaries are contiguous.
    """
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def distances_xy(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    """Euclidean distances from separate coordinate arrays (broadcasting)."""
    dx = ax - bx
    dy = ay - by
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def range_mean_variance(
    r: np.ndarray, alpha0: float, alpha: float, sigma_z2: float, variance_floor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of a range measurement given the true distance ``r`` (eq. 1).

    z ~ N(alpha0 + alpha * r, r * sigma_z^2). The variance vanishes as r -> 0, which makes
    the density singular for a robot sitting on the source; it is floored:
    ``var = max(r * sigma_z2, variance_floor)`` (``SLASSConfig.range_variance_floor``,
    default 0.01 m^2, i.e. the variance of a range of 0.1 m).
    """
    mean = alpha0 + alpha * r
    var = np.maximum(r * sigma_z2, variance_floor)
    return mean, var


def range_log_likelihood(
    z: np.ndarray | float,
    r: np.ndarray,
    alpha0: float,
    alpha: float,
    sigma_z2: float,
    variance_floor: float,
) -> np.ndarray:
    """log N(z; alpha0 + alpha r, max(r sigma_z^2, floor)) elementwise (eq. 1), broadcasting z and r.

    A negative ``z`` is a legitimate sample of the model near r = 0 and is evaluated as is.
    """
    mean, var = range_mean_variance(r, alpha0, alpha, sigma_z2, variance_floor)
    resid = z - mean
    return -0.5 * (LOG_2PI + np.log(var) + resid * resid / var)


def sample_ranges(
    r: np.ndarray,
    rng: np.random.Generator,
    alpha0: float,
    alpha: float,
    sigma_z2: float,
    variance_floor: float,
) -> np.ndarray:
    """Draw one range measurement per true distance in ``r`` (eq. 1), independently (eq. 2)."""
    mean, var = range_mean_variance(np.asarray(r, dtype=float), alpha0, alpha, sigma_z2, variance_floor)
    return mean + np.sqrt(var) * rng.standard_normal(np.shape(mean))


def measure(
    robot_positions: np.ndarray,
    source_position: np.ndarray,
    rng: np.random.Generator,
    alpha0: float,
    alpha: float,
    sigma_z2: float,
    variance_floor: float,
) -> tuple[np.ndarray, np.ndarray]:
    """All K + K(K-1)/2 ranges of one cycle (eq. 2) from the true positions.

    Returns ``(source_ranges (K,), robot_ranges (K(K-1)/2,))``, the robot ranges in
    :func:`pair_indices` order. The source ranges are drawn first, then the pair ranges.
    """
    k1, k2 = pair_indices(robot_positions.shape[0])
    r_src = distances(robot_positions, source_position[None, :])
    r_rr = distances(robot_positions[k1], robot_positions[k2])
    args = (alpha0, alpha, sigma_z2, variance_floor)
    return sample_ranges(r_src, rng, *args), sample_ranges(r_rr, rng, *args)


def unit_controls(directions: np.ndarray, step_length: float, eps: float = 1e-8) -> np.ndarray:
    """Controls ``c_k`` of norm ``step_length`` along each row of ``directions`` (K, 2).

    The paper normalises ||c_{n,k}|| = 1 (1 m per cycle). A direction of norm below
    ``eps`` gives c = 0: the robot stays where it is.
    """
    d = np.asarray(directions, dtype=float)
    norm = np.hypot(d[..., 0], d[..., 1])[..., None]  # no overflow for huge finite components
    safe = np.where(norm > eps, norm, 1.0)
    return np.where(norm > eps, d / safe * step_length, 0.0)


def motion_step(
    positions: np.ndarray, controls: np.ndarray, sigma_c2: float, rng: np.random.Generator
) -> np.ndarray:
    """x_n = x_{n-1} + c_{n-1} + n_{n-1}, n ~ N(0, sigma_c^2 I) (eq. 3-4).

    ``positions`` is (..., K, 2) (the true robots, or robot particles), ``controls`` (K, 2).
    A robot whose control is exactly zero (a stopped robot) stays put without control
    error: E||n||^2 = 2 sigma_c^2 = 0.05 m^2 applies to robots that move.
    """
    moving = np.any(controls != 0.0, axis=-1)  # (K,)
    noise = rng.standard_normal(positions.shape) * np.sqrt(sigma_c2)
    noise *= moving[:, None]
    return positions + controls + noise
