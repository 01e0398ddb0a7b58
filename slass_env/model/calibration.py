"""Calibration of the range model of eq. (1) from labelled ranges, by maximum likelihood.

Given true distances r_i and measured ranges z_i, the model z_i ~ N(alpha0 + alpha r_i,
max(r_i sigma_z2, floor)) has the log-likelihood

    l(alpha0, alpha, sigma_z2) = -1/2 sum_i [log 2 pi + log v_i + (z_i - alpha0 - alpha r_i)^2 / v_i],
    v_i = max(r_i sigma_z2, floor).

For a fixed sigma_z2 the variances v_i are fixed, so (alpha0, alpha) is the weighted least
squares fit with weights 1 / v_i (closed form); sigma_z2 is then found by maximising the
profile likelihood over log sigma_z2: first on a grid over every scale the data allow (from
where every variance is at the floor to far beyond the largest residual), then by a bounded
1-D search between the grid's best point and its neighbours. The profile may have several
local maxima (a row at r = 0 has the floor's variance at every sigma_z2); the grid keeps the
search from a wrong one, and the fit is checked to be at least as likely as every grid
point. Standard errors come from the observed information: the inverse of the numerical
Hessian of -l at the optimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .range_model import LOG_2PI, RangeModel
from .scenario import MAX_LENGTH

#: Fewest labelled ranges a fit of three parameters accepts.
MIN_POINTS = 3
#: A row this many standard deviations from the fit is flagged (a Gaussian row: 6e-7 each).
OUTLIER_SIGMA = 5.0
#: The smallest variance floor (m^2) a fit accepts: below it the weights 1 / v overflow.
MIN_FLOOR = 1e-12
#: Distances below this (m) are as good as 0 for the search's bounds (the floor's variance there).
MIN_DISTANCE = 1e-6


@dataclass(frozen=True)
class Calibration:
    """The fitted range model, its standard errors and the fit's log-likelihood."""

    model: RangeModel
    stderr: dict[str, float]
    log_likelihood: float
    num_points: int
    #: rows whose range lies more than :data:`OUTLIER_SIGMA` standard deviations from the fit:
    #: the fit is the likelihood's maximum with them in, but such a row pulls it (check it)
    outliers: tuple[int, ...] = ()

    def config_line(self) -> str:
        """The ``SLASSConfig`` keywords that use this model."""
        m = self.model
        return (
            f"SLASSConfig(alpha0={m.alpha0!r}, alpha={m.alpha!r}, sigma_z2={m.sigma_z2!r}, "
            f"range_variance_floor={m.variance_floor!r})"
        )


def _as_real_vector(name: str, value: ArrayLike) -> np.ndarray:
    a = np.asarray(value) if not isinstance(value, str) else np.asarray([value])
    if a.dtype == object or a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers, got dtype {a.dtype}")
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {a.shape}")
    return a.astype(float)


def _check(distances: ArrayLike, ranges: ArrayLike, variance_floor: float) -> tuple[np.ndarray, np.ndarray, float]:
    r = _as_real_vector("distances", distances)
    z = _as_real_vector("ranges", ranges)
    if z.shape != r.shape:
        raise ValueError(f"ranges must have the length of distances ({r.size}), got {z.size}")
    if r.size < MIN_POINTS:
        raise ValueError(f"distances: a fit needs at least {MIN_POINTS} labelled ranges, got {r.size}")
    if not np.all(np.isfinite(r)):
        raise ValueError("distances must be finite (got NaN or inf)")
    if not np.all(np.isfinite(z)):
        raise ValueError("ranges must be finite (got NaN or inf)")
    if np.any(r < 0):
        raise ValueError(f"distances must be >= 0, got {float(r.min())}")
    for name, a in (("distances", r), ("ranges", z)):
        if np.any(np.abs(a) > MAX_LENGTH):
            raise ValueError(f"{name} must be at most {MAX_LENGTH:g} m in size, got {float(np.abs(a).max()):.4g}")
    if np.ptp(r) <= 0:
        raise ValueError("distances must not all be equal: alpha0 and alpha cannot be told apart")
    floor_ok = isinstance(variance_floor, (int, float, np.integer, np.floating)) and not isinstance(
        variance_floor, bool
    )
    if not (floor_ok and math.isfinite(variance_floor) and variance_floor > 0):
        raise ValueError(f"variance_floor must be a finite number > 0, got {variance_floor!r}")
    if variance_floor < MIN_FLOOR:
        raise ValueError(
            f"variance_floor must be at least {MIN_FLOOR:g} m^2 (a variance of a range), got {variance_floor!r}"
        )
    if variance_floor > MAX_LENGTH**2:
        raise ValueError(f"variance_floor must be at most {MAX_LENGTH**2:g} m^2 (ranges up to {MAX_LENGTH:g} m), "
                         f"got {variance_floor!r}")  # fmt: skip
    return r, z, float(variance_floor)


def _neg_log_likelihood(theta: np.ndarray, r: np.ndarray, z: np.ndarray, floor: float) -> float:
    a0, a, s2 = theta
    v = np.maximum(r * s2, floor)
    resid = z - a0 - a * r
    return 0.5 * float(np.sum(LOG_2PI + np.log(v) + resid * resid / v))


def _wls(r: np.ndarray, z: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(alpha0, alpha) of the weighted least squares fit z ~ alpha0 + alpha r, weights 1 / v."""
    w = 1.0 / v
    sw, swr, swz = w.sum(), (w * r).sum(), (w * z).sum()
    swrr, swrz = (w * r * r).sum(), (w * r * z).sum()
    det = sw * swrr - swr * swr
    a = (sw * swrz - swr * swz) / det
    return float((swz - a * swr) / sw), float(a)


def calibrate_range_model(distances: ArrayLike, ranges: ArrayLike, variance_floor: float = 0.01) -> Calibration:
    """Fit alpha0, alpha, sigma_z2 of eq. (1) to labelled ranges (maximum likelihood).

    ``distances (n,)``: true distances (m, >= 0); ``ranges (n,)``: the measured ranges;
    ``variance_floor``: the model's floor (m^2), held fixed. Returns a
    :class:`Calibration` (the :class:`~slass_env.model.RangeModel`, standard errors of
    the three parameters, the log-likelihood). ``ValueError`` naming the input for fewer
    than 3 points, non-finite or negative distances, or all-equal distances.
    """
    r, z, floor = _check(distances, ranges, variance_floor)

    def profile(log_s2: float) -> float:
        s2 = math.exp(log_s2)
        a0, a = _wls(r, z, np.maximum(r * s2, floor))
        return _neg_log_likelihood(np.array([a0, a, s2]), r, z, floor)

    grid = _log_s2_grid(r, z, floor)
    values = np.array([profile(x) for x in grid])
    values[~np.isfinite(values)] = np.inf  # an overflowing scale is no candidate
    if not np.isfinite(values).any():
        raise ValueError("ranges: the likelihood is not finite at any sigma_z2; check the ranges and distances")
    best = int(np.argmin(values))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    from scipy.optimize import minimize_scalar  # not at import: scipy.optimize takes 0.4 s to load

    res = minimize_scalar(profile, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    log_s2 = float(res.x) if res.fun <= values[best] else float(grid[best])
    if profile(log_s2) > values.min() + 1e-9 * max(1.0, abs(values.min())):  # never reached: the check it claims
        raise RuntimeError("calibrate_range_model: the fit is not the likelihood's maximum over sigma_z2")
    s2 = math.exp(log_s2)
    a0, a = _wls(r, z, np.maximum(r * s2, floor))
    if not a > 0:
        raise ValueError(f"ranges: the fitted gain alpha = {a:.4g} is not positive; do the ranges grow with distance?")
    if np.count_nonzero(r * s2 > floor) < MIN_POINTS:
        raise ValueError(
            f"distances: sigma_z2 cannot be identified: at the fit, fewer than {MIN_POINTS} ranges have a variance "
            f"above the floor ({floor:g} m^2); label ranges at longer distances"
        )
    theta = np.array([a0, a, s2])
    stderr = _standard_errors(theta, r, z, floor)
    standardised = np.abs(z - a0 - a * r) / np.sqrt(np.maximum(r * s2, floor))
    outliers = tuple(int(i) for i in np.flatnonzero(standardised > OUTLIER_SIGMA))
    ll = -_neg_log_likelihood(theta, r, z, floor)
    return Calibration(RangeModel(a0, a, s2, floor), stderr, ll, int(r.size), outliers)


def _log_s2_grid(r: np.ndarray, z: np.ndarray, floor: float, points: int = 400) -> np.ndarray:
    """log sigma_z2 from where every variance r_i sigma_z2 is below the floor (the profile is
    flat below) to well above the largest squared residual per metre of the shortest positive
    distance (the profile only falls beyond)."""
    r_pos = r[r > MIN_DISTANCE]
    if r_pos.size == 0:
        r_pos = np.array([MIN_DISTANCE])
    a0, a = _wls(r, z, np.ones_like(r))
    worst = float(np.max((z - a0 - a * r) ** 2)) + float(np.var(z)) + floor
    lo = math.log(floor / float(r.max())) - 2.0
    hi = math.log(worst / float(r_pos.min())) + 4.0
    return np.linspace(lo, max(hi, lo + 1.0), points)


def _standard_errors(theta: np.ndarray, r: np.ndarray, z: np.ndarray, floor: float) -> dict[str, float]:
    """Square roots of the diagonal of the inverse observed information (central differences)."""
    h = np.maximum(np.abs(theta), 1e-3) * 1e-4
    n = theta.size
    hess = np.empty((n, n))
    f = lambda t: _neg_log_likelihood(t, r, z, floor)  # noqa: E731
    for i in range(n):
        for j in range(n):
            ei, ej = np.eye(n)[i] * h[i], np.eye(n)[j] * h[j]
            hess[i, j] = (f(theta + ei + ej) - f(theta + ei - ej) - f(theta - ei + ej) + f(theta - ei - ej)) / (
                4 * h[i] * h[j]
            )
    try:
        cov = np.linalg.inv(hess)
        se = np.sqrt(np.where(np.diag(cov) > 0, np.diag(cov), np.nan))
    except np.linalg.LinAlgError:
        se = np.full(n, np.nan)
    return dict(zip(("alpha0", "alpha", "sigma_z2"), (float(x) for x in se), strict=True))
