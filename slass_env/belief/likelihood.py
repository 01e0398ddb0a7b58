"""The filters' likelihood kernels (eq. 1 over particles), log-weight normalisation and
the outlier gate. One implementation each, shared by every belief."""

from __future__ import annotations

import numpy as np

from ..model.geometry import distances, farthest_corner_distance
from ..model.range_model import RangeModel
from .health import FilterHealth


def normalise_log(logw: np.ndarray, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Normalise log-weights along ``axis``; returns ``(normalised, log_normaliser)``.

    Subtracting the maximum first means a set of weights never underflows as a whole.
    Entries of ``-inf`` stay ``-inf``; a slice that is entirely ``-inf`` gets ``-inf``
    as its normaliser (the caller decides how to recover).
    """
    m = np.max(logw, axis=axis, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    shifted = logw - m_safe
    with np.errstate(divide="ignore", invalid="ignore"):
        log_sum = np.log(np.sum(np.exp(shifted), axis=axis, keepdims=True))
    finite = np.isfinite(m) & np.isfinite(log_sum)
    lse = np.where(finite, log_sum + m_safe, -np.inf)
    return shifted - np.where(finite, log_sum, 0.0), np.squeeze(lse, axis=axis)


def range_terms(z: np.ndarray, r: np.ndarray, model: RangeModel) -> tuple[np.ndarray, np.ndarray]:
    """``(log var, squared standardised residual)`` of ranges ``z (n,)`` against distances ``r (..., n)`` (eq. 1).

    The log-likelihood is ``-0.5 * (log 2 pi + log var + d2)``.
    """
    mean, var = model.mean_variance(r)
    resid = z - mean
    return np.log(var), resid * resid / var


def accumulate_range_loglik(acc, sx, sy, rx, ry, z: float, model: RangeModel) -> None:
    """``acc -= log var + (z - mean)^2 / var`` for one range z (eq. 1), without temporaries.

    ``(sx, sy)`` are the hypothesised source coordinates, ``(rx, ry)`` the robot's,
    broadcasting to ``acc``'s shape. The arithmetic of
    :meth:`slass_env.model.RangeModel.log_likelihood` (times -2, without the constant),
    written with in-place ufuncs: the filters' hot loop.
    """
    r = sx - rx
    dy = sy - ry
    np.multiply(r, r, out=r)
    np.multiply(dy, dy, out=dy)
    r += dy
    np.sqrt(r, out=r)
    var = np.multiply(r, model.sigma_z2, out=dy)
    np.maximum(var, model.variance_floor, out=var)
    if model.alpha != 1.0:
        r *= model.alpha
    if model.alpha0 != 0.0:
        r += model.alpha0
    resid = np.subtract(z, r, out=r)
    np.multiply(resid, resid, out=resid)
    resid /= var
    acc -= resid
    acc -= np.log(var, out=var)


def pair_log_likelihood(
    z_rr: np.ndarray, robot_particles: np.ndarray, pairs, keep: np.ndarray, model: RangeModel
) -> np.ndarray:
    """log p(z_rr | x^(i)) up to a constant, (M_r,), over the kept pair ranges (eq. 1-2)."""
    if not keep.any():
        return np.zeros(robot_particles.shape[0])
    k1, k2 = pairs[0][keep], pairs[1][keep]
    log_var, d2 = range_terms(z_rr[keep], distances(robot_particles[:, k1], robot_particles[:, k2]), model)
    return -0.5 * np.sum(log_var + d2, axis=-1)


def plausible_ranges(z: np.ndarray, r_max: np.ndarray | float, model: RangeModel, gate_sigma: float) -> np.ndarray:
    """Keep-mask over ranges ``z``: False for a range no distance in ``[0, r_max]`` explains.

    The outlier gate. A range is implausible when, even at the distance in [0, r_max] that
    fits it best, it lies more than ``gate_sigma`` standard deviations from its mean
    (eq. 1): a range of 1e4 m in a 150 m area, say. Such a range is left out of the
    cycle's update instead of collapsing every weight onto whichever particle is least
    wrong. ``r_max`` is physical (the farthest the nodes can be apart under the current
    belief and area), not the particles' spread, so a belief that has drifted away from
    the truth still receives the ranges that can pull it back.
    """
    if z.size == 0:
        return np.ones(0, dtype=bool)
    r_fit = np.clip((z - model.alpha0) / model.alpha, 0.0, r_max)
    mean, var = model.mean_variance(r_fit)
    return np.abs(z - mean) <= gate_sigma * np.sqrt(var)  # no overflow for a range of 1e300


def gate_ranges(
    z_src, z_rr, robot_particles, pairs, area, model: RangeModel, gate_sigma: float, health: FilterHealth
) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the source and robot ranges to use this cycle (:func:`plausible_ranges`).

    Source ranges may reach the farthest corner of the area from any robot particle; pair
    ranges the largest particle pair distance plus the area's diagonal. Gated ranges are
    recorded in ``health``.
    """
    keep_src = plausible_ranges(z_src, farthest_corner_distance(robot_particles, area).max(axis=0), model, gate_sigma)
    k1, k2 = pairs
    x0, y0, x1, y1 = area
    diagonal = float(np.hypot(x1 - x0, y1 - y0))
    r_rr_max = distances(robot_particles[:, k1], robot_particles[:, k2]).max(axis=0) + diagonal if k1.size else 0.0
    keep_rr = plausible_ranges(z_rr, r_rr_max, model, gate_sigma)
    health.record_gated("source", keep_src)
    health.record_gated("robot", keep_rr)
    return keep_src, keep_rr
