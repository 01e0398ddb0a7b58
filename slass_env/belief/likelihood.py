"""The filters' likelihood kernels (eq. 1 over particles), log-weight normalisation and
the outlier gate. One implementation each, shared by every belief.

Two range likelihoods (``SLASSConfig.likelihood``): the paper's Gaussian eq. (1), and
``"robust"`` (:class:`RobustLikelihood`), a Gaussian / NLOS-outlier mixture. Both are
computed as the "terms" ``-2 log p(z | r) - log 2 pi``, which is ``log var + d2`` for the
Gaussian (d2 the squared standardised residual); the weights take ``-terms / 2``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..model.geometry import distances
from ..model.range_model import RangeModel
from . import kernels, kernels_likelihood

if TYPE_CHECKING:
    from ..model.config import SLASSConfig
    from .health import FilterHealth


class RobustLikelihood(NamedTuple):
    """The ``"robust"`` range likelihood: a Gaussian / NLOS-outlier mixture.

    p(z | r) = (1 - eps) N(z; m, v) + eps q(z - m), q(e) = (Phi(e / s) - Phi((e - B) / s)) / B,

    with m = alpha0 + alpha r, v = s^2 = max(r sigma_z2, floor) (eq. 1) and Phi the standard
    normal CDF. q is the density of the eq. (1) noise plus a bias uniform on [0, B]: a
    non-line-of-sight range can only be too long, by up to B. A range 30 m too long costs
    the Gaussian ~ 30^2 / (2 v) nats (~ 45 at r = 100 m) and at most ~ log(1/eps) + log(B / s)
    here (~ 4), so one NLOS range no longer wipes out the particles near the truth.
    ``weight`` is eps (``robust_outlier_weight``), ``outlier_range`` B (``robust_outlier_range``).
    """

    weight: float
    outlier_range: float

    @classmethod
    def from_config(cls, config: SLASSConfig) -> RobustLikelihood | None:
        """The config's robust likelihood, or ``None`` for the paper's Gaussian one."""
        if config.likelihood != "robust":
            return None
        return cls(float(config.robust_outlier_weight), float(config.robust_outlier_range))


_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)


def robust_range_terms(z: np.ndarray, r: np.ndarray, model: RangeModel, robust: RobustLikelihood) -> np.ndarray:
    """``-2 log p(z | r) - log 2 pi`` of the robust likelihood (:class:`RobustLikelihood`), elementwise.

    The numpy form of the compiled :func:`slass_env.belief.kernels.source_loglik_robust`
    (same formulas): the mixture by log-add-exp; the outlier density's CDF difference
    from the tail it lies in (log erfc, with its asymptotic series beyond 20 so that it
    never underflows), or by erf across 0.
    """
    eps, b = robust
    mean, var = model.mean_variance(r)
    e = z - mean
    log_gauss = math.log1p(-eps) - 0.5 * (np.log(var) + e * e / var)
    if eps == 0:
        return -2.0 * log_gauss
    s = np.sqrt(var)
    lo, hi = (e - b) / s * _INV_SQRT2, e / s * _INV_SQRT2
    log_out = math.log(eps) + _LOG_SQRT_2PI - math.log(2.0 * b) + _log_uniform_noise(lo, hi)
    top, low = np.maximum(log_gauss, log_out), np.minimum(log_gauss, log_out)
    return -2.0 * (top + np.log1p(np.exp(low - top)))


def _log_erfc(x: np.ndarray) -> np.ndarray:
    """log erfc(x) for x >= 0 (:func:`slass_env.belief.kernels_likelihood._log_erfc`)."""
    from scipy.special import erfc  # not at import: scipy.special takes 0.3 s to load

    x = np.asarray(x, dtype=float)
    near = x < kernels_likelihood.LOG_ERFC_SERIES_FROM
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = np.where(near, kernels_likelihood.LOG_ERFC_SERIES_FROM, x)
        t = 0.5 / (xs * xs)
        series = -(xs * xs) - (np.log(xs) + 0.5 * math.log(math.pi)) + np.log1p(t * (-1.0 + t * (3.0 - 15.0 * t)))
        return np.where(near, np.log(erfc(np.where(near, x, 0.0))), series)


def _log_uniform_noise(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """log(erfc(lo) - erfc(hi)) (:func:`slass_env.belief.kernels_likelihood._log_uniform_noise`), lo < hi."""
    from scipy.special import erf  # not at import: scipy.special takes 0.3 s to load

    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    upper, lower = lo >= 0.0, hi <= 0.0
    a = np.where(upper, lo, np.where(lower, -hi, 0.0))
    c = np.where(upper, hi, np.where(lower, -lo, 1.0))
    la = _log_erfc(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tails = la + np.log1p(-np.exp(_log_erfc(c) - la))
        across = np.log(erf(hi) - erf(lo))
    return np.where(upper | lower, tails, across)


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


def accumulate_range_loglik(
    acc: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    rx: np.ndarray,
    ry: np.ndarray,
    z: np.ndarray,
    keep: np.ndarray,
    model: RangeModel,
    robust: RobustLikelihood | None = None,
    zero: bool = False,
) -> None:
    """``acc -= sum_k (log var + (z_k - mean)^2 / var)`` over the kept robots (eq. 1), in place
    (``zero``: from ``acc = 0``, whatever it held); ``acc`` C-contiguous (``ValueError`` otherwise).

    The filters' hot loop, for a batch of E envs: ``acc, sx, sy (R, S)`` are R rows of
    hypothesised source coordinates, the rows of env e being ``e * R/E ... (e + 1) * R/E - 1``;
    ``rx, ry (R, K)`` the robot positions each row is conditioned on; ``z, keep (E, K)``
    the env's source ranges and gate mask. The arithmetic of
    :meth:`slass_env.model.RangeModel.log_likelihood` (times -2, without the constant),
    compiled: :func:`slass_env.belief.kernels.source_loglik`. With ``robust``, the terms
    of the robust likelihood (:func:`robust_range_terms`) instead:
    :func:`slass_env.belief.kernels.source_loglik_robust`.
    """
    if not acc.flags.c_contiguous:
        raise ValueError("accumulate_range_loglik: acc must be C-contiguous (the kernel runs over it as one array)")
    rpe = acc.shape[0] // z.shape[0]
    args = (acc, sx, sy, rx, ry, z, keep, rpe, model.alpha0, model.alpha, model.sigma_z2, model.variance_floor)
    if robust is None:
        kernels.source_loglik(*args, zero)
    else:
        kernels.source_loglik_robust(*args, robust.weight, robust.outlier_range, zero)


def pair_log_likelihood(
    z_rr: np.ndarray,
    robot_particles: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray],
    keep: np.ndarray,
    model: RangeModel,
    robust: RobustLikelihood | None = None,
) -> np.ndarray:
    """log p(z_rr | x^(i)) up to a constant over the kept pair ranges (eq. 1-2), per env.

    ``z_rr, keep (N, P)``, ``robot_particles (N, M_r, K, 2)``: returns ``(N, M_r)`` (the
    unbatched shapes ``(P,)``, ``(M_r, K, 2)`` -> ``(M_r,)`` work too). With ``robust``,
    the robust likelihood (:func:`robust_range_terms`).
    """
    k1, k2 = pairs
    if k1.size == 0:
        return np.zeros(robot_particles.shape[:-2])
    z = np.where(keep, z_rr, 0.0)[..., None, :]  # a gated range (1e300, say) is never squared
    r = distances(robot_particles[..., k1, :], robot_particles[..., k2, :])
    if robust is not None:
        return -0.5 * np.sum(np.where(keep[..., None, :], robust_range_terms(z, r, model, robust), 0.0), axis=-1)
    log_var, d2 = range_terms(z, r, model)
    return -0.5 * np.sum(np.where(keep[..., None, :], log_var + d2, 0.0), axis=-1)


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
        return np.ones(z.shape, dtype=bool)
    r_fit = np.clip((z - model.alpha0) / model.alpha, 0.0, r_max)
    mean, var = model.mean_variance(r_fit)
    return np.abs(z - mean) <= gate_sigma * np.sqrt(var)  # no overflow for a range of 1e300


def gate_ranges(
    z_src: np.ndarray,
    z_rr: np.ndarray,
    robot_particles: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray],
    area: tuple[float, float, float, float],
    model: RangeModel,
    gate_sigma: float,
    healths: Sequence[FilterHealth] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Masks ``(N, K)``, ``(N, P)`` of the source and robot ranges to use this cycle (:func:`plausible_ranges`).

    ``z_src (N, K)``, ``z_rr (N, P)``, ``robot_particles (N, M_r, K, 2)``. Source ranges may
    reach the farthest corner of the area from any robot particle; pair ranges the largest
    particle pair distance plus the area's diagonal. Gated ranges are recorded in
    ``healths[n]`` (one :class:`FilterHealth` per env), when given.
    """
    x0, y0, x1, y1 = area
    r_src, r_rr = np.empty(z_src.shape), np.empty(z_rr.shape)
    kernels.gate_bounds(robot_particles, pairs[0], pairs[1], x0, y0, x1, y1, r_src, r_rr)
    keep_src = plausible_ranges(z_src, r_src, model, gate_sigma)
    keep_rr = plausible_ranges(z_rr, r_rr + float(np.hypot(x1 - x0, y1 - y0)), model, gate_sigma)
    if healths is not None:
        for n in np.flatnonzero(~(keep_src.all(axis=1) & keep_rr.all(axis=1))).tolist():
            healths[n].record_gated("source", keep_src[n])
            healths[n].record_gated("robot", keep_rr[n])
    return keep_src, keep_rr
