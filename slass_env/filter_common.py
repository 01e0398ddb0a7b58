"""What the RBPF and the two-stage filter share: input checks, log-weight normalisation,
outlier gating, weighted estimates and the recovery record."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .models import num_pairs, range_mean_variance


@dataclass
class FilterHealth:
    """What the filter did about numerical trouble, cumulative since construction.

    Reported by the environments in ``info["filter"]``.
    ``gated_ranges``: ranges dropped as outliers (no particle within ``gate_sigma``
    standard deviations); ``weight_resets``: updates whose weights were all non-finite or
    zero at a level and were reset to uniform; ``robot_resamples``/``source_resamples``:
    resampling events (source: rows resampled).
    """

    gated_ranges: int = 0
    weight_resets: int = 0
    robot_resamples: int = 0
    source_resamples: int = 0
    last_gated: list[str] = field(default_factory=list)

    def record_gated(self, level: str, keep: np.ndarray) -> None:
        """Note the ranges of ``level`` ("source" or "robot") that ``keep`` leaves out."""
        dropped = np.flatnonzero(~keep)
        self.last_gated.extend(f"{level}[{int(k)}]" for k in dropped)
        self.gated_ranges += int(dropped.size)

    def as_dict(self) -> dict:
        return {
            "gated_ranges": self.gated_ranges,
            "weight_resets": self.weight_resets,
            "robot_resamples": self.robot_resamples,
            "source_resamples": self.source_resamples,
            "last_gated": list(self.last_gated),
        }


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def check_controls(controls, num_robots: int) -> np.ndarray:
    """(K, 2) finite float controls, or ``ValueError`` naming ``controls``."""
    c = np.asarray(controls)
    if c.dtype == object or not (np.issubdtype(c.dtype, np.floating) or np.issubdtype(c.dtype, np.integer)):
        raise ValueError(f"controls must be a numeric array of shape ({num_robots}, 2), got dtype {c.dtype}")
    if c.shape != (num_robots, 2):
        raise ValueError(f"controls must have shape ({num_robots}, 2), got {c.shape}")
    c = c.astype(float)
    if not np.all(np.isfinite(c)):
        raise ValueError("controls must be finite (got NaN or inf)")
    return c


def check_ranges(source_ranges, robot_ranges, num_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate the ranges of one cycle: ``source_ranges (K,)``, ``robot_ranges (K(K-1)/2,)``.

    Negative values are legitimate samples of the Gaussian model near r = 0 and pass.
    """
    out = []
    for name, value, n in (("source_ranges", source_ranges, num_robots),
                           ("robot_ranges", robot_ranges, num_pairs(num_robots))):
        if value is None and n == 0:
            value = np.zeros(0)
        a = np.asarray(value)
        if a.dtype == object or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
        if a.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},) for {num_robots} robots, got {a.shape}")
        a = a.astype(float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite (got NaN or inf): {a.tolist()}")
        out.append(a)
    return out[0], out[1]


def normalise_log(logw: np.ndarray, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Normalise log-weights along ``axis``; returns ``(normalised, log_normaliser)``.

    Subtracting the maximum first means a set of weights never underflows as a whole.
    Entries of ``-inf`` stay ``-inf``; a slice that is entirely ``-inf`` gets ``-inf``
    as its normaliser (the caller decides how to recover).
    """
    m = np.max(logw, axis=axis, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lse = np.log(np.sum(np.exp(logw - m_safe), axis=axis, keepdims=True)) + m_safe
    lse = np.where(np.isfinite(m), lse, -np.inf)
    return logw - np.where(np.isfinite(lse), lse, 0.0), np.squeeze(lse, axis=axis)


def range_terms(z: np.ndarray, r: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """``(log var, squared standardised residual)`` of ranges ``z (n,)`` against distances ``r (..., n)`` (eq. 1).

    The log-likelihood is ``-0.5 * (log 2 pi + log var + d2)``.
    """
    mean, var = range_mean_variance(r, cfg.alpha0, cfg.alpha, cfg.sigma_z2, cfg.range_variance_floor)
    resid = z - mean
    return np.log(var), resid * resid / var


def gate_mask(d2: np.ndarray, gate_sigma: float) -> np.ndarray:
    """Keep-mask over the measurements (last axis of ``d2``): False where no hypothesis explains z.

    ``d2`` holds the squared standardised residuals with the measurement axis last. A range
    is an outlier when every hypothesis puts it more than ``gate_sigma`` standard
    deviations from its mean: it is then left out of this cycle's update (a range of
    1e4 m in a 150 m area, say) instead of collapsing every weight onto whichever particle
    is least wrong.
    """
    n = d2.shape[-1]
    if n == 0:
        return np.ones(0, dtype=bool)
    return np.min(d2.reshape(-1, n), axis=0) <= gate_sigma * gate_sigma


def weighted_mean_cov(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and covariance of ``points (N, ..., 2)`` with normalised ``weights (N,)``.

    Returns ``mean (..., 2)`` and ``cov (..., 2, 2)``.
    """
    w = weights.reshape((-1,) + (1,) * (points.ndim - 1))
    mean = np.sum(w * points, axis=0)
    d = points - mean
    cov = np.einsum("n,n...i,n...j->...ij", weights, d, d)
    return mean, cov
