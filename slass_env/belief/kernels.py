"""The filters' hot loops, compiled with numba (``cache=True``), over a batch of N envs.

Each kernel has a readable numpy twin in :mod:`slass_env.belief.kernels_numpy` with the
same arguments, and ``tests/test_kernels.py`` holds them together. Every loop runs over
one env's rows in a fixed order, so a row's result does not depend on how many envs are
in the batch: the single env (N = 1) and the batched env give the same numbers.

Kernels (their loops vectorise: :mod:`~slass_env.belief.vmath` has the exp and log):
    :func:`source_loglik`     eq. (1) for every source particle and robot, the filters' hot loop;
    :func:`source_loglik_robust` the same with the robust (Gaussian / NLOS-outlier) likelihood
                              (both in :mod:`~slass_env.belief.kernels_likelihood`, re-exported);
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

from ..model.bitgen import check_rows, draw_double, open_stream, stream, streams
from ..model.normals import _standard_normal, normals_batch, standard_normals
from .kernels_likelihood import source_loglik, source_loglik_robust
from .vmath import vexp


def normalise_rows(a: np.ndarray, b: np.ndarray, scale: float, out_log: np.ndarray, out_lin: np.ndarray) -> np.ndarray:
    """:func:`_normalise_rows` (its docstring); ``ValueError`` unless ``out_lin`` is C-contiguous."""
    if not out_lin.flags.c_contiguous:
        raise ValueError("normalise_rows: out_lin must be C-contiguous (its exps run in one flat pass)")
    # a read-only input is another type to numba (a second compilation): copy it instead
    a, b = (x if x.flags.writeable else x.copy() for x in (a, b))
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


@njit(cache=True, error_model="numpy")
def _predict_particles(
    streams: np.ndarray,
    n: int,
    robots: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    sigma_c: float,
    source: np.ndarray,
    sigma_s: float,
) -> None:  # pragma: no cover
    """:func:`predict_particles` with row ``n`` of a stream table (:mod:`~slass_env.model.bitgen`)."""
    st = open_stream(streams, n)
    m_r, n_rob, _ = robots.shape
    for i in range(m_r):
        for k in range(n_rob):
            for d in range(2):
                noise = _standard_normal(st) * sigma_c
                noise *= moving[k]
                robots[i, k, d] = (robots[i, k, d] + controls[k, d]) + noise
    if sigma_s > 0:
        n0, n1, n2 = source.shape
        for i in range(n0):
            for j in range(n1):
                for c in range(n2):
                    source[i, j, c] += _standard_normal(st) * sigma_s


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
        _predict_particles(streams, n, robots[n], controls[n], moving[n], sigma_c, sources[n], sigma_s)


@njit(cache=True, error_model="numpy")
def _draw_uniforms(streams: np.ndarray, counts: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    if counts.shape[0] > streams.shape[0] or counts.shape[0] > out.shape[0]:
        raise IndexError("more counts than generators or output rows")
    for n in range(counts.shape[0]):
        if counts[n] > out.shape[1]:
            raise IndexError("a count beyond the output's width")
    for n in range(counts.shape[0]):
        st = open_stream(streams, n)
        for i in range(counts[n]):
            out[n, i] = draw_double(st)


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
    _predict_particles(stream(rng)[None], 0, robots, controls, moving, sigma_c, source, sigma_s)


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
    _predict_batch(streams(rngs), np.asarray(envs, dtype=np.intp), robots, controls, moving, sigma_c, sources, sigma_s)


def draw_uniforms(rngs: Sequence[np.random.Generator], counts: np.ndarray, out: np.ndarray) -> None:
    """``out[n, :counts[n]]`` = the next ``counts[n]`` uniforms of ``rngs[n]`` (``Generator.random``)."""
    _draw_uniforms(streams(rngs), np.asarray(counts, dtype=np.intp), out)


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
