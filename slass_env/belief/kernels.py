"""The filters' hot loops, compiled with numba (``cache=True``), over a batch of N envs.

Each kernel has a readable numpy twin in :mod:`slass_env.belief.kernels_numpy` with the
same arguments, and ``tests/test_kernels.py`` holds them together. Every loop runs over
one env's rows in a fixed order, so a row's result does not depend on how many envs are
in the batch: the single env (N = 1) and the batched env give the same numbers.

Kernels:
    :func:`source_terms`      eq. (1) for every source particle and robot, the filters' hot loop
                              (with numpy's vectorised log of the variances' product);
    :func:`normalise_rows`    log-sum-exp normalisation of rows of log weights (eq. 8-9),
                              around numpy's vectorised exp;
    :func:`systematic_rows`   systematic resampling of rows from given uniforms;
    :func:`rbpf_resample`     the RBPF's source level, composed with the robot level into one gather;
    :func:`moments`           weighted mean and covariance of the source estimate;
    :func:`robot_moments`     weighted mean and covariance of each robot's estimate;
    :func:`predict_particles` eq. (4) for the robot particles and the source jitter, drawn
                              from an env's generator (the very stream numpy would draw);
                              :func:`predict_batch` for many envs in one call;
    :func:`draw_uniforms`     the resampling uniforms of many envs in one call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def source_terms(acc, prod, sx, sy, rx, ry, z, keep, rows_per_env, alpha0, alpha, sigma_z2, floor):  # pragma: no cover
    """``acc[r, j] -= sum_k (z_k - mean)^2 / var`` and ``prod[r, j] = prod_k var`` over the kept robots (eq. 1).

    ``acc, prod, sx, sy (R, S)``: row r holds the source hypotheses of env
    ``r // rows_per_env``; ``rx, ry (R, K)`` the robot positions the row is conditioned
    on; ``z, keep (E, K)`` the env's ranges and gate mask. The log of the variances'
    product (one log per particle, vectorised by numpy) completes eq. (1):
    :func:`slass_env.belief.likelihood.accumulate_range_loglik`. Returns False if a
    product left [1e-300, 1e300] (its log would lose the sum of logs: fall back to
    :func:`source_log_var`).
    """
    ok = True
    n_rows, n_src = acc.shape
    for r in range(n_rows):
        e = r // rows_per_env
        for j in range(n_src):
            prod[r, j] = 1.0
        for k in range(rx.shape[1]):
            if not keep[e, k]:
                continue
            xk, yk, zk = rx[r, k], ry[r, k], z[e, k]
            for j in range(n_src):
                dx = sx[r, j] - xk
                dy = sy[r, j] - yk
                dist = math.sqrt(dx * dx + dy * dy)
                var = max(dist * sigma_z2, floor)
                resid = zk - (alpha0 + alpha * dist)
                acc[r, j] -= resid * resid / var
                prod[r, j] *= var
        row_ok = True
        for j in range(n_src):
            row_ok &= (prod[r, j] < 1e300) & (prod[r, j] > 1e-300)
        ok &= row_ok
    return ok


@njit(cache=True, error_model="numpy")
def source_log_var(out, sx, sy, rx, ry, keep, rows_per_env, sigma_z2, floor):  # pragma: no cover
    """``out[r, j] = sum_k log var`` over the kept robots, one log each: the fallback of
    :func:`source_terms` for products of variances that over- or underflow."""
    n_rows, n_src = out.shape
    for r in range(n_rows):
        e = r // rows_per_env
        for j in range(n_src):
            total = 0.0
            for k in range(rx.shape[1]):
                if keep[e, k]:
                    dx = sx[r, j] - rx[r, k]
                    dy = sy[r, j] - ry[r, k]
                    total += math.log(max(math.sqrt(dx * dx + dy * dy) * sigma_z2, floor))
            out[r, j] = total


@njit(cache=True, error_model="numpy")
def row_max(a, b, scale, v):  # pragma: no cover
    """``v = a + scale * b`` row by row; returns each row's maximum, -inf for a row that
    has a NaN or +inf or is entirely -inf (a row to recover from, see :func:`row_finish`)."""
    n_rows, n = a.shape
    m = np.empty(n_rows)
    for r in range(n_rows):
        top = -np.inf
        bad = False
        for j in range(n):
            x = a[r, j] + scale * b[r, j]
            v[r, j] = x
            if x != x or x == np.inf:
                bad = True
            elif x > top:
                top = x
        m[r] = -np.inf if bad else top
    return m


@njit(cache=True, error_model="numpy")
def row_finish(v, e, m, out_log, out_lin):  # pragma: no cover
    """Given ``e = exp(v - m)`` row by row, ``out_log = v - lse``, ``out_lin = exp(v - lse)``;
    returns each row's log-sum-exp ``lse`` (-inf, ``out_log = v``, ``out_lin = 0`` for a bad row)."""
    n_rows, n = v.shape
    lse = np.empty(n_rows)
    for r in range(n_rows):
        if m[r] == -np.inf:
            lse[r] = -np.inf
            for j in range(n):
                out_log[r, j] = v[r, j]
                out_lin[r, j] = 0.0
            continue
        s0 = s1 = s2 = s3 = 0.0
        j = 0
        while j + 4 <= n:
            s0 += e[r, j]
            s1 += e[r, j + 1]
            s2 += e[r, j + 2]
            s3 += e[r, j + 3]
            j += 4
        while j < n:
            s0 += e[r, j]
            j += 1
        total = (s0 + s1) + (s2 + s3)
        log_s = math.log(total)
        inv = 1.0 / total
        for j in range(n):
            out_log[r, j] = (v[r, j] - m[r]) - log_s
            out_lin[r, j] = e[r, j] * inv
        lse[r] = log_s + m[r]
    return lse


def normalise_rows(a, b, scale, out_log, out_lin) -> np.ndarray:
    """Rows of ``v = a + scale * b`` normalised in the log domain; returns each row's log-sum-exp.

    ``out_log = v - lse`` and ``out_lin = exp(v - lse)`` (the linear weights, for
    resampling without a second exp). A row with a NaN or +inf, or entirely -inf, gets
    ``lse = -inf``, ``out_log = v`` and ``out_lin = 0``: the caller decides how to recover.
    :func:`row_max`, numpy's vectorised exp, :func:`row_finish`.
    """
    m = row_max(a, b, scale, out_log)
    e = np.subtract(out_log, np.where(np.isfinite(m), m, 0.0)[:, None], out=out_lin)
    with np.errstate(over="ignore", invalid="ignore"):
        np.exp(e, out=e)
    return row_finish(out_log, e, m, out_log, out_lin)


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
    base = math.floor(-u) + 1.0
    for q in range(m + 1):
        cnt[q] = 0
    c = 0.0
    for k in range(m):
        c += w[k]
        edge = math.floor((1.0 if k == m - 1 else c) * m - u) - base + 1.0
        cnt[min(max(int(edge), 0), m)] += 1
    total = 0
    for j in range(m):
        total += cnt[j]
        out[j] = total


@njit(cache=True, error_model="numpy")
def systematic_rows(w, u, out):  # pragma: no cover
    """Row-wise systematic resampling: ``out[r] = indices of w[r] (M,) with uniform u[r]``."""
    cnt = np.empty(w.shape[1] + 1, dtype=np.intp)
    for r in range(w.shape[0]):
        _sweep(w[r], u[r], out[r], cnt)


@njit(cache=True, error_model="numpy")
def rbpf_resample(w_s, u_s, do_s, old, new, a, robots, new_robots):  # pragma: no cover
    """The RBPF's source level within each new robot particle, and one gather (section III).

    ``a (N, M_r)`` the robot-level indices (identity where that level was not resampled);
    ``w_s (N, M_r, M_s)`` the source weights of the rows before it; ``u_s, do_s (N, M_r)``
    a uniform and a resample flag per new row; ``old, new (2, N, M_r, M_s)`` the source
    store before and after. New source particle (n, i, j) is old (n, a_i, b_ij), b_i the
    systematic indices of row a_i's weights: one gather for both levels. The robot
    particles ``robots (N, M_r, K, 2)`` are gathered into ``new_robots``.
    """
    n_env, m_r = a.shape
    for n in range(n_env):
        for i in range(m_r):
            new_robots[n, i] = robots[n, a[n, i]]
    m_s = w_s.shape[2]
    b = np.empty(m_s, dtype=np.intp)
    cnt = np.empty(m_s + 1, dtype=np.intp)
    for n in range(n_env):
        for i in range(m_r):
            src = a[n, i]
            if do_s[n, i]:
                _sweep(w_s[n, src], u_s[n, i], b, cnt)
            else:
                for j in range(m_s):
                    b[j] = j
            for c in range(2):
                for j in range(m_s):
                    new[c, n, i, j] = old[c, n, src, b[j]]


@njit(cache=True, error_model="numpy")
def moments(sx, sy, log_wr, log_ws, mean, cov):  # pragma: no cover
    """Source estimate of N envs: ``sx, sy (N, R, S)``, joint weights exp(log_wr[n, i]) exp(log_ws[n, i, j]).

    Writes ``mean (N, 2)`` and ``cov (N, 2, 2)`` (two passes: the mean, then the centred
    second moments). A row of equal log weights (every row, right after resampling) is
    summed unweighted and scaled by its one weight.
    """
    n_env, n_rows, n = log_ws.shape
    w = np.empty(n)
    for e in range(n_env):
        mx = 0.0
        my = 0.0
        for i in range(n_rows):
            wr = _row_weights(log_wr[e, i], log_ws[e, i], w)
            if wr >= 0.0:
                mx += wr * _sum(sx[e, i])
                my += wr * _sum(sy[e, i])
            else:
                mx += _dot(w, sx[e, i])
                my += _dot(w, sy[e, i])
        cxx = 0.0
        cxy = 0.0
        cyy = 0.0
        for i in range(n_rows):
            wr = _row_weights(log_wr[e, i], log_ws[e, i], w)
            if wr < 0.0:
                for j in range(n):
                    dx = sx[e, i, j] - mx
                    dy = sy[e, i, j] - my
                    cxx += w[j] * dx * dx
                    cxy += w[j] * dx * dy
                    cyy += w[j] * dy * dy
                continue
            a0 = a1 = b0 = b1 = c0 = c1 = 0.0
            j = 0
            while j + 2 <= n:
                dx0, dy0 = sx[e, i, j] - mx, sy[e, i, j] - my
                dx1, dy1 = sx[e, i, j + 1] - mx, sy[e, i, j + 1] - my
                a0 += dx0 * dx0
                a1 += dx1 * dx1
                b0 += dx0 * dy0
                b1 += dx1 * dy1
                c0 += dy0 * dy0
                c1 += dy1 * dy1
                j += 2
            if j < n:
                dx0, dy0 = sx[e, i, j] - mx, sy[e, i, j] - my
                a0 += dx0 * dx0
                b0 += dx0 * dy0
                c0 += dy0 * dy0
            cxx += wr * (a0 + a1)
            cxy += wr * (b0 + b1)
            cyy += wr * (c0 + c1)
        mean[e, 0] = mx
        mean[e, 1] = my
        cov[e, 0, 0] = cxx
        cov[e, 0, 1] = cxy
        cov[e, 1, 0] = cxy
        cov[e, 1, 1] = cyy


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
def _dot(w, x):  # pragma: no cover
    total = 0.0
    for j in range(x.shape[0]):
        total += w[j] * x[j]
    return total


@njit(cache=True, error_model="numpy")
def _row_weights(log_w_row, log_ws, w):  # pragma: no cover
    """The joint weights exp(log_w_row) exp(log_ws[j]) of a row: returned as one number
    when the row's log weights are all equal, else written to ``w`` (and -1 returned)."""
    wr = math.exp(log_w_row)
    first = log_ws[0]
    for j in range(log_ws.shape[0]):
        if log_ws[j] != first:
            for i in range(log_ws.shape[0]):
                w[i] = wr * math.exp(log_ws[i])
            return -1.0
    return wr * math.exp(first)


@njit(cache=True, error_model="numpy")
def robot_moments(points, log_w, mean, cov):  # pragma: no cover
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


@njit(cache=True, error_model="numpy")
def predict_particles(rng, robots, controls, moving, sigma_c, source, sigma_s):  # pragma: no cover
    """One env's prediction, in place (eq. 4 and the source jitter of section IV).

    ``robots (M_r, K, 2) += controls + sigma_c * n * moving_k``, n ~ N(0, 1) drawn in C
    order (what ``rng.standard_normal(robots.shape)`` would draw); then, if ``sigma_s > 0``,
    ``source (A, B, C) += sigma_s * n`` in C order of its logical shape. Numba's generator
    draws the same numbers as numpy's from the same state, and advances it.
    """
    m_r, n_rob, _ = robots.shape
    for i in range(m_r):
        for k in range(n_rob):
            for d in range(2):
                noise = rng.standard_normal() * sigma_c
                noise *= moving[k]
                robots[i, k, d] = (robots[i, k, d] + controls[k, d]) + noise
    if sigma_s > 0:
        n0, n1, n2 = source.shape
        for i in range(n0):
            for j in range(n1):
                for c in range(n2):
                    source[i, j, c] += rng.standard_normal() * sigma_s


@njit(cache=True, error_model="numpy")
def predict_batch(rngs, envs, robots, controls, moving, sigma_c, sources, sigma_s):  # pragma: no cover
    """:func:`predict_particles` for each env n in ``envs``, with generator ``rngs[n]`` (a
    ``numba.typed.List``: one call for the batch, no per-env call overhead)."""
    for n in envs:
        predict_particles(rngs[n], robots[n], controls[n], moving[n], sigma_c, sources[n], sigma_s)


@njit(cache=True, error_model="numpy")
def draw_uniforms(rngs, counts, out):  # pragma: no cover
    """``out[n, :counts[n]]`` = the next ``counts[n]`` uniforms of ``rngs[n]`` (``Generator.random``)."""
    for n in range(counts.shape[0]):
        rng = rngs[n]
        for i in range(counts[n]):
            out[n, i] = rng.random()
