"""The filters' hot loops, compiled with numba (``cache=True``), over a batch of N envs.

Each kernel has a readable numpy twin in :mod:`slass_env.belief.kernels_numpy` with the
same arguments, and ``tests/test_kernels.py`` holds them together. Every loop runs over
one env's rows in a fixed order, so a row's result does not depend on how many envs are
in the batch: the single env (N = 1) and the batched env give the same numbers.

Kernels:
    :func:`source_loglik`     eq. (1) for every source particle and robot, the filters' hot loop;
    :func:`normalise_rows`    log-sum-exp normalisation of rows of log weights (eq. 8-9);
    :func:`systematic_rows`   systematic resampling of rows from given uniforms;
    :func:`rbpf_resample`     the RBPF's source level, composed with the robot level into one gather;
    :func:`moments`           weighted mean and covariance of the source estimate;
    :func:`robot_moments`     weighted mean and covariance of each robot's estimate;
    :func:`predict_particles` eq. (4) for the robot particles and the source jitter, drawn
                              from an env's generator (the very stream numpy would draw).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Products of variances are folded into a log when they leave [1/_FOLD, _FOLD].
_FOLD = 1e150


@njit(cache=True)
def source_loglik(acc, sx, sy, rx, ry, z, keep, rows_per_env, alpha0, alpha, sigma_z2, floor):  # pragma: no cover
    """``acc[r, j] -= sum_k (log var + (z_k - mean)^2 / var)`` over the kept robots k (eq. 1).

    ``acc, sx, sy (R, S)``: row r holds the source hypotheses of env ``r // rows_per_env``;
    ``rx, ry (R, K)`` the robot positions the row is conditioned on; ``z, keep (E, K)``
    the env's ranges and gate mask. One log per particle: the K variances are multiplied
    (and folded into the log only should their product leave [1e-150, 1e150]).
    """
    n_rows, n_src = acc.shape
    n_rob = rx.shape[1]
    for r in range(n_rows):
        e = r // rows_per_env
        for j in range(n_src):
            d2 = 0.0
            prod = 1.0
            logs = 0.0
            for k in range(n_rob):
                if not keep[e, k]:
                    continue
                dx = sx[r, j] - rx[r, k]
                dy = sy[r, j] - ry[r, k]
                dist = math.sqrt(dx * dx + dy * dy)
                var = max(dist * sigma_z2, floor)
                resid = z[e, k] - (alpha0 + alpha * dist)
                d2 += resid * resid / var
                prod *= var
                if prod > _FOLD or prod < 1.0 / _FOLD:
                    logs += math.log(prod)
                    prod = 1.0
            acc[r, j] -= d2 + (logs + math.log(prod))


@njit(cache=True)
def normalise_rows(a, b, scale, out_log, out_lin):  # pragma: no cover
    """Rows of ``v = a + scale * b`` normalised in the log domain; returns each row's log-sum-exp.

    ``out_log = v - lse`` and ``out_lin = exp(v - lse)`` (the linear weights, for
    resampling without a second exp). A row with a NaN or +inf, or entirely -inf, gets
    ``lse = -inf`` and ``out_log = v``, ``out_lin = 0``: the caller decides how to recover.
    """
    n_rows, n = a.shape
    lse = np.empty(n_rows)
    for r in range(n_rows):
        m = -np.inf
        bad = False
        for j in range(n):
            v = a[r, j] + scale * b[r, j]
            out_log[r, j] = v
            if v != v or v == np.inf:
                bad = True
            elif v > m:
                m = v
        if bad or m == -np.inf:
            lse[r] = -np.inf
            for j in range(n):
                out_lin[r, j] = 0.0
            continue
        s = 0.0
        for j in range(n):
            ej = math.exp(out_log[r, j] - m)
            out_lin[r, j] = ej
            s += ej
        log_s = math.log(s)
        for j in range(n):
            out_log[r, j] = (out_log[r, j] - m) - log_s
            out_lin[r, j] /= s
        lse[r] = log_s + m
    return lse


@njit(cache=True)
def _sweep(w, u, out):  # pragma: no cover
    """Systematic indices of the normalised weights ``w (M,)`` with the uniform ``u`` into ``out``.

    Pointer j = (u + j) / M picks the first particle whose cumulative weight exceeds it
    (the last one should round-off leave the sum short): exactly
    :func:`~slass_env.belief.resampling.systematic_resample`.
    """
    m = w.shape[0]
    k = 0
    c = w[0]
    for j in range(m):
        p = (u + j) / m
        while k < m - 1 and c <= p:
            k += 1
            c += w[k]
        out[j] = k


@njit(cache=True)
def systematic_rows(w, u, out):  # pragma: no cover
    """Row-wise systematic resampling: ``out[r] = indices of w[r] (M,) with uniform u[r]``."""
    for r in range(w.shape[0]):
        _sweep(w[r], u[r], out[r])


@njit(cache=True)
def rbpf_resample(w_s, u_s, do_s, old, new, a):  # pragma: no cover
    """The RBPF's source level within each new robot particle, and one gather (section III).

    ``a (N, M_r)`` the robot-level indices (identity where that level was not resampled);
    ``w_s (N, M_r, M_s)`` the source weights of the rows before it; ``u_s, do_s (N, M_r)``
    a uniform and a resample flag per new row; ``old, new (2, N, M_r, M_s)`` the source
    store before and after. New source particle (n, i, j) is old (n, a_i, b_ij), b_i the
    systematic indices of row a_i's weights: one gather for both levels.
    """
    n_env, m_r = a.shape
    m_s = w_s.shape[2]
    b = np.empty(m_s, dtype=np.intp)
    for n in range(n_env):
        for i in range(m_r):
            src = a[n, i]
            if do_s[n, i]:
                _sweep(w_s[n, src], u_s[n, i], b)
            else:
                for j in range(m_s):
                    b[j] = j
            for c in range(2):
                for j in range(m_s):
                    new[c, n, i, j] = old[c, n, src, b[j]]


@njit(cache=True)
def moments(sx, sy, log_wr, log_ws, mean, cov):  # pragma: no cover
    """Source estimate of N envs: ``sx, sy (N, R, S)``, joint weights exp(log_wr[n, i]) exp(log_ws[n, i, j]).

    Writes ``mean (N, 2)`` and ``cov (N, 2, 2)`` (two passes: the mean, then the centred
    second moments). A row of equal log weights takes its exp once.
    """
    n_env, n_rows, n = log_ws.shape
    w = np.empty(n)
    for e in range(n_env):
        mx = 0.0
        my = 0.0
        for i in range(n_rows):
            _row_weights(log_wr[e, i], log_ws[e, i], w)
            for j in range(n):
                mx += w[j] * sx[e, i, j]
                my += w[j] * sy[e, i, j]
        cxx = 0.0
        cxy = 0.0
        cyy = 0.0
        for i in range(n_rows):
            _row_weights(log_wr[e, i], log_ws[e, i], w)
            for j in range(n):
                dx = sx[e, i, j] - mx
                dy = sy[e, i, j] - my
                cxx += w[j] * dx * dx
                cxy += w[j] * dx * dy
                cyy += w[j] * dy * dy
        mean[e, 0] = mx
        mean[e, 1] = my
        cov[e, 0, 0] = cxx
        cov[e, 0, 1] = cxy
        cov[e, 1, 0] = cxy
        cov[e, 1, 1] = cyy


@njit(cache=True)
def _row_weights(log_w_row, log_ws, w):  # pragma: no cover
    """``w[j] = exp(log_w_row) * exp(log_ws[j])``, one exp for a row of equal log weights."""
    wr = math.exp(log_w_row)
    first = log_ws[0]
    uniform = True
    for j in range(log_ws.shape[0]):
        if log_ws[j] != first:
            uniform = False
            break
    if uniform:
        ws = wr * math.exp(first)
        for j in range(log_ws.shape[0]):
            w[j] = ws
    else:
        for j in range(log_ws.shape[0]):
            w[j] = wr * math.exp(log_ws[j])


@njit(cache=True)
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


@njit(cache=True)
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
