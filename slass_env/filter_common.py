"""What the RBPF and the two-stage filter share: input checks, log-weight normalisation,
outlier gating, weighted estimates and the recovery record."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .models import distances, num_pairs, range_mean_variance
from .resampling import effective_sample_size


@dataclass
class FilterHealth:
    """What the filter did about numerical trouble, cumulative since construction.

    Reported by the environments in ``info["filter"]``.
    ``gated_ranges``: ranges dropped as outliers (no physically possible distance within
    ``gate_sigma`` standard deviations, :func:`plausible_ranges`); ``weight_resets``: updates whose weights were all non-finite or
    zero at a level, whose update was skipped (previous weights kept); ``robot_resamples``/``source_resamples``:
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


def check_array(name: str, value, shape: tuple, hint: str = "") -> np.ndarray:
    """``value`` as a finite float array of ``shape``, or a ``ValueError`` naming ``name``.

    Shared by the filters (controls, ranges) and the environments (actions); nothing is
    changed before it returns. ``hint`` is appended to the shape message.
    """
    a = np.asarray(value)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"{name} must be a numeric array of shape {shape}, got dtype {a.dtype}")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}{hint}, got {a.shape}")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (got NaN or inf): {a.tolist()}")
    return a


def check_controls(controls, num_robots: int) -> np.ndarray:
    """(K, 2) finite float controls, or ``ValueError`` naming ``controls``."""
    return check_array("controls", controls, (num_robots, 2))


def check_ranges(source_ranges, robot_ranges, num_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate the ranges of one cycle: ``source_ranges (K,)``, ``robot_ranges (K(K-1)/2,)``.

    Negative values are legitimate samples of the Gaussian model near r = 0 and pass.
    ``robot_ranges`` may be ``None`` for a single robot.
    """
    p = num_pairs(num_robots)
    if robot_ranges is None and p == 0:
        robot_ranges = np.zeros(0)
    return (check_array("source_ranges", source_ranges, (num_robots,), f" for {num_robots} robots"),
            check_array("robot_ranges", robot_ranges, (p,), f" for {num_robots} robots"))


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


def range_terms(z: np.ndarray, r: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """``(log var, squared standardised residual)`` of ranges ``z (n,)`` against distances ``r (..., n)`` (eq. 1).

    The log-likelihood is ``-0.5 * (log 2 pi + log var + d2)``.
    """
    mean, var = range_mean_variance(r, cfg.alpha0, cfg.alpha, cfg.sigma_z2, cfg.range_variance_floor)
    resid = z - mean
    return np.log(var), resid * resid / var


def plausible_ranges(z: np.ndarray, r_max: np.ndarray | float, cfg, gate_sigma: float) -> np.ndarray:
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
    r_fit = np.clip((z - cfg.alpha0) / cfg.alpha, 0.0, r_max)
    mean, var = range_mean_variance(r_fit, cfg.alpha0, cfg.alpha, cfg.sigma_z2, cfg.range_variance_floor)
    return np.abs(z - mean) <= gate_sigma * np.sqrt(var)  # no overflow for a range of 1e300


def farthest_corner_distance(points: np.ndarray, area) -> np.ndarray:
    """Largest distance from each point (..., 2) to a corner of ``area`` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = area
    dx = np.maximum(np.abs(points[..., 0] - x0), np.abs(points[..., 0] - x1))
    dy = np.maximum(np.abs(points[..., 1] - y0), np.abs(points[..., 1] - y1))
    return np.hypot(dx, dy)


def accumulate_range_loglik(acc, sx, sy, rx, ry, z: float, cfg) -> None:
    """``acc -= log var + (z - mean)^2 / var`` for one range z (eq. 1), without temporaries.

    ``(sx, sy)`` are the hypothesised source coordinates, ``(rx, ry)`` the robot's,
    broadcasting to ``acc``'s shape. The arithmetic of
    :func:`slass_env.models.range_log_likelihood` (times -2, without the constant), written
    with in-place ufuncs: the filters' hot loop.
    """
    r = sx - rx
    dy = sy - ry
    np.multiply(r, r, out=r)
    np.multiply(dy, dy, out=dy)
    r += dy
    np.sqrt(r, out=r)
    var = np.multiply(r, cfg.sigma_z2, out=dy)
    np.maximum(var, cfg.range_variance_floor, out=var)
    if cfg.alpha != 1.0:
        r *= cfg.alpha
    if cfg.alpha0 != 0.0:
        r += cfg.alpha0
    resid = np.subtract(z, r, out=r)
    np.multiply(resid, resid, out=resid)
    resid /= var
    acc -= resid
    acc -= np.log(var, out=var)


def gate_ranges(z_src, z_rr, robot_particles, pairs, cfg, gate_sigma, health) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the source and robot ranges to use this cycle (:func:`plausible_ranges`).

    Source ranges may reach the farthest corner of the area from any robot particle; pair
    ranges the largest particle pair distance plus the area's diagonal. Gated ranges are
    recorded in ``health``.
    """
    keep_src = plausible_ranges(z_src, farthest_corner_distance(robot_particles, cfg.area).max(axis=0), cfg, gate_sigma)
    k1, k2 = pairs
    r_rr_max = distances(robot_particles[:, k1], robot_particles[:, k2]).max(axis=0) + cfg.area_diagonal if k1.size else 0.0
    keep_rr = plausible_ranges(z_rr, r_rr_max, cfg, gate_sigma)
    health.record_gated("source", keep_src)
    health.record_gated("robot", keep_rr)
    return keep_src, keep_rr


def weighted_mean_cov(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and covariance of ``points (N, ..., 2)`` with normalised ``weights (N,)``.

    Returns ``mean (..., 2)`` and ``cov (..., 2, 2)``.
    """
    flat = points.reshape(points.shape[0], -1)
    mean = weights @ flat
    d = flat - mean
    wd = d * weights[:, None]
    lead = points.shape[1:-1]
    dd = d.reshape((points.shape[0], -1, 2))
    wdd = wd.reshape(dd.shape)
    cov = np.einsum("nai,naj->aij", wdd, dd) if lead else wdd[:, 0].T @ dd[:, 0]
    return mean.reshape(points.shape[1:]), cov.reshape(lead + (2, 2))


class BeliefEstimates:
    """Estimates shared by the two beliefs, cached until the particles next change.

    Subclasses provide ``_robot_particles``, ``log_robot_weights``, ``log_source_weights``,
    ``_source_points_and_weights()`` and clear ``self._estimates`` in predict/update.
    Returned arrays are fresh copies.
    """

    robot_weights = property(lambda self: np.exp(self.log_robot_weights), doc="normalised w^(i), (M_r,)")
    source_weights = property(lambda self: np.exp(self.log_source_weights), doc="normalised source weights")

    def _cached(self, key, compute):
        if key not in self._estimates:
            self._estimates[key] = compute()
        return tuple(a.copy() for a in self._estimates[key])

    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (K, 2) and covariance (K, 2, 2) of the robot positions."""
        return self._cached("robots", lambda: weighted_mean_cov(self._robot_particles, self.robot_weights))

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (2,) and covariance (2, 2) of the source position."""
        return self._cached("source", lambda: weighted_mean_cov(*self._source_points_and_weights()))

    def robot_ess(self) -> float:
        """Effective sample size of the robot level."""
        return float(effective_sample_size(self.robot_weights))

    def source_ess(self) -> np.ndarray:
        """Effective sample size of each source set."""
        return effective_sample_size(self.source_weights)
