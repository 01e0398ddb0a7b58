"""The filters' hot loops, compiled with numba (``cache=True``), over a batch of N envs.

Each kernel has a readable numpy twin in :mod:`slass_env.belief.kernels_numpy` with the
same arguments, and ``tests/test_kernels.py`` holds them together. Every loop runs over
one env's rows in a fixed order, so a row's result does not depend on how many envs are
in the batch: the single env (N = 1) and the batched env give the same numbers.

Kernels (their loops vectorise: :mod:`~slass_env.belief.vmath` has the exp and log):
    :func:`source_loglik`     eq. (1) for every source particle and robot, the filters' hot loop;
    :func:`source_loglik_robust` the same with the robust (Gaussian / NLOS-outlier) likelihood;
    :func:`normalise_rows`    log-sum-exp normalisation of rows of log weights (eq. 8-9);
    :func:`systematic_rows`   systematic resampling of rows from given uniforms;
    :func:`rbpf_resample`     the RBPF's source level, composed with the robot level into one gather;
    :func:`moments`           weighted mean and covariance of the source estimate;
    :func:`robot_moments`     weighted mean and covariance of each robot's estimate;
    :func:`gate_bounds`       the outlier gate's largest plausible distances;
    :func:`predict_particles` eq. (4) for the robot particles and the source jitter, drawn
                              from an env's generator (the very stream numpy would draw);
                              :func:`predict_batch` for many envs in one call;
    :func:`standard_normals`  numpy's ``Generator.standard_normal`` (its ziggurat, the same
                              numbers), twice as fast as numba's: every kernel's normals;
                              :func:`normals_batch` for many envs in one call (both from
                              :mod:`slass_env.model.normals`, which the world draws with too);
    :func:`draw_uniforms`     the resampling uniforms of many envs in one call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from ..model.bitgen import (
    addresses,
    check_rows,
    close_stream,
    draw_double,
    is_pcg64,
    open_pcg64,
    open_stream,
    stream_address,
)
from ..model.normals import _standard_normal, normals_batch, standard_normals
from .vmath import vexp, vlog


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
    for r in np.flatnonzero(fallback):  # a product near over- or underflow: one log per variance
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


def normalise_rows(a: np.ndarray, b: np.ndarray, scale: float, out_log: np.ndarray, out_lin: np.ndarray) -> np.ndarray:
    """:func:`_normalise_rows` (its docstring); ``ValueError`` unless ``out_lin`` is C-contiguous."""
    if not out_lin.flags.c_contiguous:
        raise ValueError("normalise_rows: out_lin must be C-contiguous (its exps run in one flat pass)")
    return _normalise_rows(a, b, scale, out_log, out_lin)


@njit(cache=True, error_model="numpy")
def _normalise_rows(
    a: np.ndarray, b: np.ndarray, scale: float, out_log: np.ndarray, out_lin: np.ndarray
) -> np.ndarray:  # pragma: no cover
    """Rows of ``v = a + scale * b`` normalised in the log domain; returns each row's log-sum-exp.

    ``out_log = v - lse`` and ``out_lin = exp(v - lse)`` (the linear weights, for
    resampling without a second exp). A row with a NaN or +inf, or entirely -inf, gets
    ``lse = -inf``, ``out_log = v`` and ``out_lin = 0``: the caller decides how to recover.
    Row by row: v and its maximum; then the exp (:func:`~slass_env.belief.vmath.vexp`) in
    one pass over all rows (a loop per row of a few dozen weights pays its set-up and
    remainder each time: a fifth of the cost); then row by row the sum and the
    normalisation (a faulty row's exps are taken of NaN and discarded). ``out_log`` may be
    ``a`` itself; ``out_lin`` is C-contiguous.
    """
    n_rows, n = a.shape
    lse = np.empty(n_rows)
    tops = np.empty(n_rows)
    for r in range(n_rows):
        bad = False
        for j in range(n):
            x = a[r, j] + scale * b[r, j]
            out_log[r, j] = x
            bad |= (x != x) | (x == np.inf)
        top = _max(out_log[r])
        tops[r] = np.nan if bad or top == -np.inf else top  # NaN: a faulty row
        for j in range(n):
            out_lin[r, j] = out_log[r, j] - top
    flat = out_lin.reshape(-1)
    for i in range(flat.shape[0]):
        flat[i] = vexp(flat[i])
    for r in range(n_rows):
        top = tops[r]
        if top != top:
            lse[r] = -np.inf
            for j in range(n):
                out_lin[r, j] = 0.0
            continue
        lin = out_lin[r]
        total = _sum(lin)
        log_s = math.log(total)
        inv = 1.0 / total
        for j in range(n):
            out_log[r, j] = (out_log[r, j] - top) - log_s
            out_lin[r, j] *= inv
        lse[r] = log_s + top
    return lse


@njit(cache=True, error_model="numpy")
def _sweep(w, u, out, cnt):  # pragma: no cover
    """Systematic indices of the normalised weights ``w (M,)`` with the uniform ``u`` into ``out``.

    Pointers (u + j) / M, j = 0..M-1: particle k is copied ``floor(M C_k - u) -
    floor(M C_{k-1} - u)`` times, C the cumulative weights with C_{M-1} set to 1 (so that
    exactly M copies are made): exactly
    :func:`~slass_env.belief.resampling.systematic_resample_rows` on one row. Without
    branches: ``cnt (M + 1,)`` counts where each particle's copies end, and index j is the
    number of particles whose copies end at or before j.
    """
    m = w.shape[0]
    base = np.floor(-u) + 1.0  # np.floor: a float (math.floor's int costs two conversions a step)
    for q in range(m + 1):
        cnt[q] = 0
    c = 0.0
    for k in range(m):
        c += w[k]
        edge = np.floor((1.0 if k == m - 1 else c) * m - u) - base + 1.0
        cnt[min(max(int(edge), 0), m)] += 1
    total = 0
    for j in range(m):
        total += cnt[j]
        out[j] = total


@njit(cache=True, error_model="numpy")
def systematic_rows(w: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """Row-wise systematic resampling: ``out[r] = indices of w[r] (M,) with uniform u[r]``."""
    cnt = np.empty(w.shape[1] + 1, dtype=np.intp)
    for r in range(w.shape[0]):
        _sweep(w[r], u[r], out[r], cnt)


@njit(cache=True, error_model="numpy")
def rbpf_resample(
    w_s: np.ndarray,
    u_s: np.ndarray,
    do_s: np.ndarray,
    old: np.ndarray,
    new: np.ndarray,
    a: np.ndarray,
    robots: np.ndarray,
    new_robots: np.ndarray,
    w: float,
    mean: np.ndarray,
    cov: np.ndarray,
    log_ws: np.ndarray,
    log_s: float,
) -> None:  # pragma: no cover
    """The RBPF's source level within each new robot particle, and one gather (section III).

    ``a (N, M_r)`` the robot-level indices (identity where that level was not resampled);
    ``w_s (N, M_r, M_s)`` the source weights of the rows before it; ``u_s, do_s (N, M_r)``
    a uniform and a resample flag per new row; ``old, new (2, N, M_r, M_s)`` the source
    store before and after. New source particle (n, i, j) is old (n, a_i, b_ij), b_i the
    systematic indices of row a_i's weights: one gather for both levels. The robot
    particles ``robots (N, M_r, K, 2)`` are gathered into ``new_robots``. With ``w > 0``
    (every particle of every env now has the joint weight w), the source estimate of the
    new particles goes to ``mean (N, 2)``, ``cov (N, 2, 2)`` in the same pass (sums about an
    old particle of the env, so that the covariance keeps its digits), and the source log
    weights ``log_ws (N, M_r, M_s)`` are set to ``log_s`` (-log M_s), an env at a time.
    """
    n_env, m_r = a.shape
    m_s = w_s.shape[2]
    n_rob = robots.shape[2]
    if robots.shape[3] != 2 or new_robots.shape != robots.shape:
        raise ValueError("robots and new_robots must be (N, M_r, K, 2) alike")
    b = np.empty(m_s, dtype=np.intp)
    cnt = np.empty(m_s + 1, dtype=np.intp)
    for n in range(n_env):
        for i in range(m_r):  # element by element: a slice assignment makes two views a particle
            for k in range(n_rob):
                new_robots[n, i, k, 0] = robots[n, a[n, i], k, 0]
                new_robots[n, i, k, 1] = robots[n, a[n, i], k, 1]
        x0, y0 = old[0, n, a[n, 0], 0], old[1, n, a[n, 0], 0]  # replaced by the first new particle
        sums = (0.0, 0.0, 0.0, 0.0, 0.0)
        for i in range(m_r):
            src = a[n, i]
            if do_s[n, i]:
                _sweep(w_s[n, src], u_s[n, i], b, cnt)
            else:
                for j in range(m_s):
                    b[j] = j
            if i == 0:
                x0, y0 = old[0, n, src, b[0]], old[1, n, src, b[0]]
            for j in range(m_s):
                x = old[0, n, src, b[j]]
                y = old[1, n, src, b[j]]
                new[0, n, i, j] = x
                new[1, n, i, j] = y
                sums = _add_moments(sums, x - x0, y - y0)
        if w > 0.0:
            log_ws[n] = log_s  # one fill of the env's rows, not a loop per row
            _equal_weight_moments(x0, y0, sums, m_r * m_s, w, mean[n], cov[n])


@njit(cache=True, error_model="numpy", inline="always")
def _add_moments(sums, dx, dy):  # pragma: no cover
    """``sums + (dx, dy, dx dx, dx dy, dy dy)``: the running sums of :func:`_equal_weight_moments`."""
    return (sums[0] + dx, sums[1] + dy, sums[2] + dx * dx, sums[3] + dx * dy, sums[4] + dy * dy)


@njit(cache=True, error_model="numpy")
def _equal_weight_moments(x0, y0, sums, count, w, mean, cov):  # pragma: no cover
    """Mean and covariance of ``count`` points of weight w from their sums about (x0, y0):
    ``sums = (sum dx, sum dy, sum dx dx, sum dx dy, sum dy dy)``, d = point - (x0, y0). The
    weights sum to ``w count`` (1 up to round-off); the result is the weighted mean and the
    weighted second moment about it, as the two-pass form computes them."""
    ax, ay, bxx, bxy, byy = sums
    dmx = (w * count - 1.0) * x0 + w * ax
    dmy = (w * count - 1.0) * y0 + w * ay
    mean[0] = x0 + dmx
    mean[1] = y0 + dmy
    cov[0, 0] = w * (bxx - 2.0 * dmx * ax + count * dmx * dmx)
    cov[1, 1] = w * (byy - 2.0 * dmy * ay + count * dmy * dmy)
    cov[0, 1] = cov[1, 0] = w * (bxy - dmx * ay - dmy * ax + count * dmx * dmy)


@njit(cache=True, error_model="numpy")
def moments(
    sx: np.ndarray, sy: np.ndarray, log_wr: np.ndarray, log_ws: np.ndarray, mean: np.ndarray, cov: np.ndarray
) -> None:  # pragma: no cover
    """Source estimate of N envs: ``sx, sy (N, R, S)``, joint weights exp(log_wr[n, i]) exp(log_ws[n, i, j]).

    Writes ``mean (N, 2)`` and ``cov (N, 2, 2)``: two passes (the mean, then the centred
    second moments); an env whose weights are all equal (every env right after
    resampling) takes the one-pass sums of :func:`rbpf_resample` about its first particle,
    so that the estimate is the same whichever kernel made it.
    """
    n_env, n_rows, n = log_ws.shape
    for e in range(n_env):
        if _all_equal(log_wr[e]) and _all_equal(log_ws[e].ravel()):
            x0, y0 = sx[e, 0, 0], sy[e, 0, 0]
            sums = (0.0, 0.0, 0.0, 0.0, 0.0)
            for i in range(n_rows):
                for j in range(n):
                    sums = _add_moments(sums, sx[e, i, j] - x0, sy[e, i, j] - y0)
            w = math.exp(log_wr[e, 0]) * math.exp(log_ws[e, 0, 0])
            _equal_weight_moments(x0, y0, sums, n_rows * n, w, mean[e], cov[e])
            continue
        mx = my = 0.0
        for i in range(n_rows):
            wr = math.exp(log_wr[e, i])
            for j in range(n):
                wj = wr * math.exp(log_ws[e, i, j])
                mx += wj * sx[e, i, j]
                my += wj * sy[e, i, j]
        cxx = cxy = cyy = 0.0
        for i in range(n_rows):
            wr = math.exp(log_wr[e, i])
            for j in range(n):
                wj = wr * math.exp(log_ws[e, i, j])
                dx, dy = sx[e, i, j] - mx, sy[e, i, j] - my
                cxx += wj * dx * dx
                cxy += wj * dx * dy
                cyy += wj * dy * dy
        mean[e, 0], mean[e, 1] = mx, my
        cov[e, 0, 0], cov[e, 1, 1] = cxx, cyy
        cov[e, 0, 1] = cov[e, 1, 0] = cxy


@njit(cache=True, error_model="numpy")
def _all_equal(x):  # pragma: no cover
    first = x[0]
    for v in x:
        if v != first:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _sum(x):  # pragma: no cover
    """Sum of a row, four running sums (no reassociation by the compiler needed)."""
    s0 = s1 = s2 = s3 = 0.0
    n = x.shape[0]
    j = 0
    while j + 4 <= n:
        s0 += x[j]
        s1 += x[j + 1]
        s2 += x[j + 2]
        s3 += x[j + 3]
        j += 4
    while j < n:
        s0 += x[j]
        j += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, error_model="numpy")
def _max(x):  # pragma: no cover
    """Largest entry of a row without NaN, four running maxima."""
    m0 = m1 = m2 = m3 = -np.inf
    n = x.shape[0]
    j = 0
    while j + 4 <= n:
        m0 = max(m0, x[j])
        m1 = max(m1, x[j + 1])
        m2 = max(m2, x[j + 2])
        m3 = max(m3, x[j + 3])
        j += 4
    while j < n:
        m0 = max(m0, x[j])
        j += 1
    return max(max(m0, m1), max(m2, m3))


@njit(cache=True, error_model="numpy")
def robot_moments(points: np.ndarray, log_w: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:  # pragma: no cover
    """Robot estimates of N envs: ``points (N, M, K, 2)``, weights exp(log_w (N, M)).

    Writes ``mean (N, K, 2)`` and ``cov (N, K, 2, 2)``.
    """
    n_env, m, n_rob, _ = points.shape
    w = np.empty(m)
    for e in range(n_env):
        for i in range(m):
            w[i] = math.exp(log_w[e, i])
        for k in range(n_rob):
            mx = 0.0
            my = 0.0
            for i in range(m):
                mx += w[i] * points[e, i, k, 0]
                my += w[i] * points[e, i, k, 1]
            cxx = 0.0
            cxy = 0.0
            cyy = 0.0
            for i in range(m):
                dx = points[e, i, k, 0] - mx
                dy = points[e, i, k, 1] - my
                cxx += w[i] * dx * dx
                cxy += w[i] * dx * dy
                cyy += w[i] * dy * dy
            mean[e, k, 0] = mx
            mean[e, k, 1] = my
            cov[e, k, 0, 0] = cxx
            cov[e, k, 0, 1] = cxy
            cov[e, k, 1, 0] = cxy
            cov[e, k, 1, 1] = cyy


@njit(cache=True, error_model="numpy", inline="always")
def _corner_offsets(x, y, x0, y0, x1, y1):  # pragma: no cover
    """The offsets of (x, y) to the farthest corner of the area, per axis."""
    return max(abs(x - x0), abs(x - x1)), max(abs(y - y0), abs(y - y1))


@njit(cache=True, error_model="numpy")
def gate_bounds(
    robots: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    r_src: np.ndarray,
    r_rr: np.ndarray,
) -> None:  # pragma: no cover
    """The outlier gate's largest plausible distances of N envs, over the robot particles
    ``robots (N, M_r, K, 2)``: ``r_src (N, K)`` from each robot to the farthest corner of
    the area (x0, y0, x1, y1), ``r_rr (N, P)`` between the robots of each pair (k1, k2).

    The corner distance is the largest ``math.hypot`` over the particles, taken only over
    those whose squared distance (a vectorised pass) is within a relative 1e-9 of the
    largest: the particle of the largest hypot is always among them (both are within a few
    ulp of the true distance), so the result is the plain loop's, at M_r / (a few) calls."""
    n_env, m_r, n_rob, _ = robots.shape
    for n in range(n_env):
        for k in range(n_rob):
            s_top = 0.0
            for i in range(m_r):
                dx, dy = _corner_offsets(robots[n, i, k, 0], robots[n, i, k, 1], x0, y0, x1, y1)
                s_top = max(s_top, dx * dx + dy * dy)
            near = s_top * (1.0 - 1e-9)
            top = 0.0
            for i in range(m_r):
                dx, dy = _corner_offsets(robots[n, i, k, 0], robots[n, i, k, 1], x0, y0, x1, y1)
                if dx * dx + dy * dy >= near:
                    top = max(top, math.hypot(dx, dy))
            r_src[n, k] = top
        for p in range(k1.shape[0]):
            top = 0.0
            for i in range(m_r):
                dx = robots[n, i, k1[p], 0] - robots[n, i, k2[p], 0]
                dy = robots[n, i, k1[p], 1] - robots[n, i, k2[p], 1]
                top = max(top, math.sqrt(dx * dx + dy * dy))
            r_rr[n, p] = top


@njit(cache=True, error_model="numpy", inline="always")
def _jitter(st, robots, controls, moving, sigma_c, source, sigma_s):  # pragma: no cover
    """:func:`predict_particles` on an open stream (either kind: compiled for each); returns the stream."""
    m_r, n_rob, _ = robots.shape
    for i in range(m_r):
        for k in range(n_rob):
            for d in range(2):
                x, st = _standard_normal(st)
                noise = x * sigma_c
                noise *= moving[k]
                robots[i, k, d] = (robots[i, k, d] + controls[k, d]) + noise
    if sigma_s > 0:
        n0, n1, n2 = source.shape
        for i in range(n0):
            for j in range(n1):
                for c in range(n2):
                    x, st = _standard_normal(st)
                    source[i, j, c] += x * sigma_s
    return st


@njit(cache=True, error_model="numpy")
def _predict_particles(
    stream: int,
    robots: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    sigma_c: float,
    source: np.ndarray,
    sigma_s: float,
) -> None:  # pragma: no cover
    if is_pcg64(stream):  # the inline PCG64 stream's own loop (no branch on the path a draw)
        close_stream(_jitter(open_pcg64(stream), robots, controls, moving, sigma_c, source, sigma_s))
    else:
        close_stream(_jitter(open_stream(stream), robots, controls, moving, sigma_c, source, sigma_s))


@njit(cache=True, error_model="numpy")
def _predict_batch(
    streams: np.ndarray,
    envs: np.ndarray,
    robots: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    sigma_c: float,
    sources: np.ndarray,
    sigma_s: float,
) -> None:  # pragma: no cover
    check_rows(streams, envs)
    for n in envs:
        _predict_particles(streams[n], robots[n], controls[n], moving[n], sigma_c, sources[n], sigma_s)


@njit(cache=True, error_model="numpy")
def _draw_uniforms(streams: np.ndarray, counts: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    if counts.shape[0] > streams.shape[0] or counts.shape[0] > out.shape[0]:
        raise IndexError("more counts than generators or output rows")
    for n in range(counts.shape[0]):
        if counts[n] > out.shape[1]:
            raise IndexError("a count beyond the output's width")
    for n in range(counts.shape[0]):
        if counts[n] == 0:
            continue
        st = open_stream(streams[n])
        for i in range(counts[n]):
            out[n, i], st = draw_double(st)
        close_stream(st)


def predict_particles(
    rng: np.random.Generator,
    robots: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    sigma_c: float,
    source: np.ndarray,
    sigma_s: float,
) -> None:
    """One env's prediction, in place (eq. 4 and the source jitter of section IV).

    ``robots (M_r, K, 2) += controls + sigma_c * n * moving_k``, n ~ N(0, 1) drawn in C
    order (what ``rng.standard_normal(robots.shape)`` would draw); then, if ``sigma_s > 0``,
    ``source (A, B, C) += sigma_s * n`` in C order of its logical shape. The normals are
    numpy's from the same state (:func:`_standard_normal`), and advance it.
    """
    _predict_particles(stream_address(rng), robots, controls, moving, sigma_c, source, sigma_s)


def predict_batch(
    rngs: Sequence[np.random.Generator],
    envs: np.ndarray,
    robots: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    sigma_c: float,
    sources: np.ndarray,
    sigma_s: float,
) -> None:
    """:func:`predict_particles` for each env n in ``envs`` with generator ``rngs[n]``, in one
    compiled call (``rngs`` best a :class:`~slass_env.model.bitgen.Generators`)."""
    _predict_batch(
        addresses(rngs), np.asarray(envs, dtype=np.intp), robots, controls, moving, sigma_c, sources, sigma_s
    )


def draw_uniforms(rngs: Sequence[np.random.Generator], counts: np.ndarray, out: np.ndarray) -> None:
    """``out[n, :counts[n]]`` = the next ``counts[n]`` uniforms of ``rngs[n]`` (``Generator.random``)."""
    _draw_uniforms(addresses(rngs), np.asarray(counts, dtype=np.intp), out)


__all__ = [
    "source_loglik",
    "source_loglik_robust",
    "normalise_rows",
    "systematic_rows",
    "rbpf_resample",
    "moments",
    "robot_moments",
    "gate_bounds",
    "predict_particles",
    "predict_batch",
    "draw_uniforms",
    "standard_normals",
    "normals_batch",
]
