"""The likelihood of eq. (1) over every source particle and robot: the filters' hot loop, compiled with numba.

Part of :mod:`slass_env.belief.kernels` (which re-exports both kernels), in a module of its
own: :func:`source_loglik` (the Gaussian range model) and :func:`source_loglik_robust` (the
Gaussian / NLOS-outlier mixture of :class:`~slass_env.belief.likelihood.RobustLikelihood`),
with their per-row helpers. Their readable numpy twins are
:func:`slass_env.belief.kernels_numpy.source_loglik` and ``source_loglik_robust``;
``tests/test_kernels.py`` holds them together. A row's result does not depend on how many
envs are in the batch.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .vmath import vlog


@njit(cache=True, error_model="numpy")
def source_loglik(
    acc: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    rx: np.ndarray,
    ry: np.ndarray,
    z: np.ndarray,
    keep: np.ndarray,
    rows_per_env: int,
    alpha0: float,
    alpha: float,
    sigma_z2: float,
    floor: float,
    zero: bool = False,
) -> None:  # pragma: no cover
    """``acc[r, j] -= sum_k (log var + (z_k - mean)^2 / var)`` over the kept robots (eq. 1).

    ``acc, sx, sy (R, S)``: row r holds the source hypotheses of env ``r // rows_per_env``
    (``acc`` C-contiguous); ``rx, ry (R, K)`` the robot positions the row is conditioned on;
    ``z, keep (E, K)`` the env's ranges and gate mask. A row takes one pass per kept robot
    (:func:`_robot_by_robot_row`), or, with K = 2 or 3 robots all kept (the common case), one
    pass for all of them (:func:`_fused_row`: the same operations in the same order, so the
    same numbers, at 10-15 % less). Then one log per particle, of the product of its K
    variances (vectorised, :func:`~slass_env.belief.vmath.vlog`), in one pass over all rows
    (rows of a few dozen particles: a loop per row pays its set-up and remainder each
    time); a row whose products leave [1e-300, 1e300] takes one ``math.log`` per variance
    instead. With ``zero``, ``acc`` starts from 0.
    """
    n_rows, n_src = acc.shape
    n_rob = rx.shape[1]
    flat = acc.reshape(-1)
    prod = np.empty((n_rows, n_src))
    fallback = np.zeros(n_rows, dtype=np.bool_)
    for r in range(n_rows):
        e = r // rows_per_env
        if (n_rob == 2 or n_rob == 3) and _all_kept(keep[e]):
            ok = _fused_row(acc[r], prod[r], sx[r], sy[r], rx[r], ry[r], z[e], zero, alpha0, alpha, sigma_z2, floor)
        else:
            ok = _robot_by_robot_row(
                acc[r], prod[r], sx[r], sy[r], rx[r], ry[r], z[e], keep[e], zero, alpha0, alpha, sigma_z2, floor
            )
        if not ok:
            fallback[r] = True
            for j in range(n_src):
                prod[r, j] = 1.0  # vlog(1) = 0 exactly: the pass below leaves the row as it is
    flat_prod = prod.reshape(-1)
    for i in range(flat.shape[0]):
        flat[i] -= vlog(flat_prod[i])
    for r in np.flatnonzero(fallback):  # type: ignore[assignment]  # r: an integer either way; a product near over- or underflow: one log per variance
        e = r // rows_per_env
        for k in range(n_rob):
            if keep[e, k]:
                for j in range(n_src):
                    dx = sx[r, j] - rx[r, k]
                    dy = sy[r, j] - ry[r, k]
                    acc[r, j] -= math.log(max(math.sqrt(dx * dx + dy * dy) * sigma_z2, floor))


@njit(cache=True, error_model="numpy", inline="always")
def _term(sxj, syj, xk, yk, zk, alpha0, alpha, sigma_z2, floor):  # pragma: no cover
    """``(resid^2 / var, var)`` of one source particle and one robot (eq. 1)."""
    dx = sxj - xk
    dy = syj - yk
    dist = math.sqrt(dx * dx + dy * dy)
    var = max(dist * sigma_z2, floor)
    resid = zk - (alpha0 + alpha * dist)
    return resid * resid / var, var


@njit(cache=True, error_model="numpy", inline="always")
def _all_kept(keep_e):  # pragma: no cover
    for k in range(keep_e.shape[0]):
        if not keep_e[k]:
            return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _in_range(p):  # pragma: no cover
    """The product of variances is one ``vlog`` can take (a normal float, not near over- or underflow)."""
    return (p < 1e300) & (p > 1e-300)


@njit(cache=True, error_model="numpy", inline="always")
def _robot_by_robot_row(acc, prod, sx, sy, rx, ry, z, keep, zero, alpha0, alpha, sigma_z2, floor):  # pragma: no cover
    """One row of :func:`source_loglik`, a pass per kept robot: ``acc -= terms``, ``prod *= var``
    (from 1, and from ``acc = 0`` with ``zero``); returns whether every product is in range."""
    n_src = acc.shape[0]
    for j in range(n_src):
        prod[j] = 1.0
        if zero:
            acc[j] = 0.0
    for k in range(rx.shape[0]):
        if not keep[k]:
            continue
        xk, yk, zk = rx[k], ry[k], z[k]
        for j in range(n_src):
            t, var = _term(sx[j], sy[j], xk, yk, zk, alpha0, alpha, sigma_z2, floor)
            acc[j] -= t
            prod[j] *= var
    ok = True
    for j in range(n_src):
        ok &= _in_range(prod[j])
    return ok


@njit(cache=True, error_model="numpy", inline="always")
def _fused_row(acc, prod, sx, sy, rx, ry, z, zero, alpha0, alpha, sigma_z2, floor):  # pragma: no cover
    """:func:`_robot_by_robot_row` for K = 2 or 3 robots, all kept, in one pass over the row:
    the same operations in the same order (``acc - t_0 - t_1 [- t_2]``, ``(var_0 var_1) [var_2]``,
    the product from 1 exact), so the same numbers, without a loop per robot."""
    n_src = acc.shape[0]
    x0, y0, z0, x1, y1, z1 = rx[0], ry[0], z[0], rx[1], ry[1], z[1]
    ok = True
    if rx.shape[0] == 2:
        for j in range(n_src):
            t0, v0 = _term(sx[j], sy[j], x0, y0, z0, alpha0, alpha, sigma_z2, floor)
            t1, v1 = _term(sx[j], sy[j], x1, y1, z1, alpha0, alpha, sigma_z2, floor)
            a = 0.0 if zero else acc[j]
            acc[j] = (a - t0) - t1
            p = v0 * v1
            prod[j] = p
            ok &= _in_range(p)
        return ok
    x2, y2, z2 = rx[2], ry[2], z[2]
    for j in range(n_src):
        t0, v0 = _term(sx[j], sy[j], x0, y0, z0, alpha0, alpha, sigma_z2, floor)
        t1, v1 = _term(sx[j], sy[j], x1, y1, z1, alpha0, alpha, sigma_z2, floor)
        t2, v2 = _term(sx[j], sy[j], x2, y2, z2, alpha0, alpha, sigma_z2, floor)
        a = 0.0 if zero else acc[j]
        acc[j] = ((a - t0) - t1) - t2
        p = (v0 * v1) * v2
        prod[j] = p
        ok &= _in_range(p)
    return ok


_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_LOG_SQRT_PI = 0.5 * math.log(math.pi)

#: From this argument on, log erfc(x) takes its asymptotic series (erfc(20) ~ 5e-176).
LOG_ERFC_SERIES_FROM = 20.0


@njit(cache=True, error_model="numpy", inline="always")
def _log_erfc(x: float) -> float:  # pragma: no cover
    """log erfc(x) for x >= 0: ``math.log(math.erfc(x))`` below 20, else the asymptotic series
    -x^2 - log(x sqrt(pi)) + log(1 - t + 3 t^2 - 15 t^3), t = 1 / (2 x^2) (relative error < 3e-10;
    no underflow however far out)."""
    if x < LOG_ERFC_SERIES_FROM:
        return math.log(math.erfc(x))
    t = 0.5 / (x * x)
    return -(x * x) - (math.log(x) + _LOG_SQRT_PI) + math.log1p(t * (-1.0 + t * (3.0 - 15.0 * t)))


@njit(cache=True, error_model="numpy", inline="always")
def _log_uniform_noise(lo: float, hi: float) -> float:  # pragma: no cover
    """log(Phi(sqrt 2 hi) - Phi(sqrt 2 lo)) + log 2, lo < hi: from the tail it lies in (erfc),
    or by erf across 0, so that it keeps its digits (-inf when it is 0 to double precision)."""
    if lo >= 0.0:
        a, c = lo, hi
    elif hi <= 0.0:
        a, c = -hi, -lo
    else:
        return math.log(math.erf(hi) - math.erf(lo))
    la = _log_erfc(a)
    return la + math.log1p(-math.exp(_log_erfc(c) - la))


@njit(cache=True, error_model="numpy", inline="always")
def _robust_term(e: float, var: float, log_1m_eps: float, log_eps: float, b: float) -> float:  # pragma: no cover
    """``-2 log p - log 2 pi`` of the robust likelihood for the residual ``e = z - mean`` and
    variance ``var``: p = (1 - eps) N(e; 0, var) + eps (Phi(e / s) - Phi((e - b) / s)) / b."""
    log_gauss = log_1m_eps - 0.5 * (math.log(var) + e * e / var)
    if log_eps == -np.inf:
        return -2.0 * log_gauss
    s = math.sqrt(var)
    lo, hi = (e - b) / s * _INV_SQRT2, e / s * _INV_SQRT2
    log_out = log_eps + _LOG_SQRT_2PI - math.log(2.0 * b) + _log_uniform_noise(lo, hi)
    top, low = max(log_gauss, log_out), min(log_gauss, log_out)
    return -2.0 * (top + math.log1p(math.exp(low - top)))


@njit(cache=True, error_model="numpy")
def source_loglik_robust(
    acc: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    rx: np.ndarray,
    ry: np.ndarray,
    z: np.ndarray,
    keep: np.ndarray,
    rows_per_env: int,
    alpha0: float,
    alpha: float,
    sigma_z2: float,
    floor: float,
    eps: float,
    outlier_range: float,
    zero: bool = False,
) -> None:  # pragma: no cover
    """:func:`source_loglik` with the robust likelihood: ``acc[r, j] -= sum_k kept terms``,
    ``terms = -2 log p(z_k | dist) - log 2 pi`` of the Gaussian / NLOS-outlier mixture
    (:class:`~slass_env.belief.likelihood.RobustLikelihood`; eps the outlier weight, the
    outliers' bias uniform on [0, outlier_range]); ``zero`` as :func:`source_loglik`'s."""
    n_rows, n_src = acc.shape
    n_rob = rx.shape[1]
    log_1m_eps = math.log1p(-eps)
    log_eps = math.log(eps) if eps > 0 else -np.inf
    for r in range(n_rows):
        e = r // rows_per_env
        if zero:
            for j in range(n_src):
                acc[r, j] = 0.0
        for k in range(n_rob):
            if not keep[e, k]:
                continue
            xk, yk, zk = rx[r, k], ry[r, k], z[e, k]
            for j in range(n_src):
                dx = sx[r, j] - xk
                dy = sy[r, j] - yk
                dist = math.sqrt(dx * dx + dy * dy)
                var = max(dist * sigma_z2, floor)
                acc[r, j] -= _robust_term(zk - (alpha0 + alpha * dist), var, log_1m_eps, log_eps, outlier_range)
