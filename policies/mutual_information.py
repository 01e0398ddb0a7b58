"""Predicted mutual information of the paper's control objective (eq. 10-11), with its gradient.

Equation numbers refer to Xu, Zhang, Chen, "RF-Based Simultaneous Localization and
Source Seeking for Multi-Robot Systems" (``shared/paper/slass-paper.tex``).

Objective
---------
For the robot particles ``x^(i)`` (already moved by the candidate controls, eq. 11) with
weights ``w^(i)`` and their source particles ``x0^(i,j)`` with weights ``w^(i,j)``,
eq. (10) is

    I = sum_i w^(i) I_i,        I_i = I(x0 ; z | robots = x^(i)),

where ``z`` is the K-vector of the next source->robot ranges. Given source particle j,
the ranges are independent Gaussians (eq. 1): ``z_k ~ N(alpha0 + alpha r_ijk, v_ijk)``,
``r_ijk = ||x^(i)_k - x0^(i,j)||``, ``v_ijk = max(r_ijk sigma2, variance_floor)``
(:func:`slass_env.models.range_mean_variance`). So ``p_i(z) = sum_j w^(i,j) N_ij(z)`` is
a Gaussian mixture and

    I_i = H(p_i) - sum_j w^(i,j) H(z | j),     H(z | j) = 0.5 sum_k log(2 pi e v_ijk).

The source belief is discrete, so ``I_i`` is also the mutual information between the
particle index J and z, ``I_i = H(W_i) - E[H(J | z)]`` with ``H(W_i) = -sum_j w_ij log w_ij``
the entropy of the (duplicate-merged) particle weights. Written per component,

    I_i = H(W_i) - sum_j w_ij E_{z ~ N_ij}[ -log gamma_ij(z) ],
    gamma_ij(z) = w_ij N_ij(z) / p_i(z)     (the posterior responsibility of j).

This identity is exact; it is the same as ``H(p_i) - sum_j w_ij H(z|j)`` with the
Gaussian self-term ``E[-log N_ij]`` integrated in closed form, so only the bounded,
smooth quantity ``-log gamma`` (0 for a component that no other component overlaps)
is left to Monte Carlo. That removes most of the variance of the plain estimator.

Estimator (all defaults are keyword options of both public functions)
--------------------------------------------------------------------
1. Robot particles, ``n_robot`` (default 16). If at most ``n_robot`` robot particles
   have positive weight, all are used with their exact weights. Otherwise
   ``n_robot`` of them are chosen by systematic selection on the normalised weights
   (fixed offset 0.5, in the given particle order) and each pick counts
   ``1/n_robot``; a particle picked several times is evaluated once. The selection
   depends on the weights only, never on the positions, so the estimate is a smooth
   function of ``robot_positions``. Unselected particles get a zero gradient.
   Selected particles that are exact duplicates (same positions, source particles and
   source weights, as a resampled belief has) are evaluated once; this is exact, not
   an approximation (step 4 makes the per-particle estimate a function of that
   particle's data only).
2. Source particles. Within each selected robot particle, exact duplicate source
   particles are merged (weights summed) and zero-weight ones dropped; the merged
   components are ordered lexicographically by position. All of them enter the
   mixture density ``p_i`` (no truncation of the inner sum) and ``H(W_i)``.
3. Outer expectation, ``n_outer`` (default 24). If there are at most ``n_outer``
   merged components, every component is used with its exact weight; otherwise
   ``n_outer`` components are chosen by systematic selection on the merged weights
   (fixed offset 0.5, in the lexicographic order, which stratifies them in space),
   each counting ``1/n_outer``.
4. Draws, ``n_draws`` (default 4, even). Each selected component gets ``n_draws``
   reparameterised points ``z = mean + sqrt(var) * eps`` with standard-normal
   ``eps`` in antithetic pairs (``eps``, ``-eps``). The ``eps`` table
   ``(n_outer, n_draws, K)`` is drawn once from ``numpy.random.default_rng(seed)``
   (``seed`` default 0) and shared by all robot particles and all calls: common random
   numbers. The function is therefore deterministic (same inputs, same bits) and
   smooth in the robot positions, and its gradient flows through the points.
5. The log-sum-exp over the mixture and its derivatives are evaluated with batched
   matrix products in chunks of robot particles of at most ``chunk_elements``
   (default 2**20) point x component entries, so the pairwise terms
   ``(points x components x K)`` are never materialised for the whole belief.

The gradient is analytic (differentiating the same estimator, including the sample
points), so it matches central finite differences of :func:`mutual_information` to
round-off. The only non-smooth points are those of the model itself (the variance
floor, a robot exactly on a source particle).

Accuracy and cost (measured by ``tests/test_mutual_information.py`` and
``benchmarks/bench_mi.py`` against brute-force Monte Carlo with >= 1e5 samples on
broad, concentrated and multimodal beliefs at the paper's particle counts):
within 5 % / 0.05 nats; one value-and-gradient call takes a few milliseconds at
K = 3 with (M_r, M_s) = (300, 300). Larger ``n_robot``, ``n_outer`` and ``n_draws``
trade time (linear in each) for accuracy. Results are in nats, float64 throughout.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slass_env.models import range_mean_variance

__all__ = [
    "DEFAULT_ESTIMATOR_OPTIONS",
    "mutual_information",
    "mutual_information_and_gradient",
]

LOG_2PI = float(np.log(2.0 * np.pi))

DEFAULT_ESTIMATOR_OPTIONS: dict[str, Any] = {
    "n_robot": 16,
    "n_outer": 24,
    "n_draws": 4,
    "seed": 0,
    "chunk_elements": 2**20,
    "merge_duplicates": True,
}

_EPS_CACHE: dict[tuple[int, int, int, int], np.ndarray] = {}


# --------------------------------------------------------------------------- helpers


def _radical_inverse(n: np.ndarray, base: int) -> np.ndarray:
    """Van der Corput radical inverse of the integers ``n`` in ``base``."""
    n = n.copy()
    out = np.zeros(n.shape)
    f = 1.0 / base
    while np.any(n > 0):
        out += f * (n % base)
        n //= base
        f /= base
    return out


def _common_draws(n_outer: int, n_draws: int, num_robots: int, seed: int) -> np.ndarray:
    """The fixed standard-normal table ``(n_outer, n_draws, K)``, antithetic in the draws.

    A stratified spherical-radial design of ``N = n_outer * n_draws / 2`` points
    ``eps = rho * d``, each paired with ``-eps``:

    * radii: the chi_K distribution is cut into ``N`` equal-probability strata and
      stratum ``i`` is represented by the radius whose square is the conditional mean
      of ``rho^2`` in it, so the table has ``mean(eps eps^T)`` trace exactly ``K``
      and well-represented tails (plain inverse-CDF quasi-random points with few
      points under-represent the tails and bias the estimate high);
    * the strata are assigned to points in van der Corput (bit-reversal) order, so
      any prefix of slots (used when a belief has fewer than ``n_outer`` merged
      components) still spans the whole radial range;
    * directions: a Halton sequence in bases 3, 5, 7, ... shifted modulo 1 by a
      Cranley-Patterson rotation from ``numpy.random.default_rng(seed)``, mapped
      through the normal quantile function and normalised (uniform on the sphere);
      for K = 1 the direction is +1 (the antithetic pair gives -1);
    * finally the K > 1 table is whitened (symmetric square root of its second-moment
      matrix), so that ``mean(eps eps^T) = I`` exactly.
    """
    from scipy.special import chdtr, chdtri, ndtri

    key = (n_outer, n_draws, num_robots, seed)
    eps = _EPS_CACHE.get(key)
    if eps is None:
        primes = [3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41]
        if num_robots > len(primes):
            raise ValueError(f"at most {len(primes)} robots are supported, got {num_robots}")
        half = n_draws // 2
        n_pts = n_outer * half
        k = num_robots
        # radii: conditional mean of rho^2 ~ chi2_k in each of n_pts equal-probability strata;
        # E[rho^2 1{rho^2 < c}] = k * F_{k+2}(c)
        edges = chdtri(k, 1.0 - np.arange(n_pts + 1) / n_pts)  # upper-tail inverse: cdf^{-1}(i/N)
        edges[0], edges[-1] = 0.0, np.inf
        upper = np.where(np.isinf(edges[1:]), 1.0, chdtr(k + 2, np.where(np.isinf(edges[1:]), 0.0, edges[1:])))
        lower = chdtr(k + 2, edges[:-1])
        rho = np.sqrt(k * (upper - lower) * n_pts)
        order = np.argsort(_radical_inverse(np.arange(n_pts), 2), kind="stable")
        rank = np.empty(n_pts, dtype=np.intp)
        rank[order] = np.arange(n_pts)
        rho = rho[rank]
        if k == 1:
            d = np.ones((n_pts, 1))
        else:
            n = np.arange(1, n_pts + 1)
            shift = np.random.default_rng(seed).random(k)
            u = np.stack([(_radical_inverse(n, b) + sh) % 1.0 for b, sh in zip(primes, shift)], axis=-1)
            g = ndtri(np.clip(u, 1e-12, 1.0 - 1e-12))
            d = g / np.linalg.norm(g, axis=1, keepdims=True)
        pts = rho[:, None] * d
        if k > 1 and n_pts >= k:
            # whiten (symmetric square root) so that mean(eps eps^T) = I exactly
            evals, evecs = np.linalg.eigh(pts.T @ pts / n_pts)
            pts = pts @ (evecs / np.sqrt(evals)) @ evecs.T
        half_eps = pts.reshape(n_outer, half, k)
        eps = np.concatenate([half_eps, -half_eps], axis=1)
        eps.setflags(write=False)
        _EPS_CACHE[key] = eps
    return eps


def _systematic(weights: np.ndarray, n: int, offset: float = 0.5) -> np.ndarray:
    """Indices of ``n`` systematic picks from normalised ``weights`` (last axis), in order."""
    cdf = np.cumsum(weights, axis=-1)
    cdf /= cdf[..., -1:]
    points = (np.arange(n) + offset) / n
    if cdf.ndim == 1:
        idx = np.searchsorted(cdf, points, side="right")
    else:
        idx = np.stack([np.searchsorted(c, points, side="right") for c in cdf])
    return np.minimum(idx, weights.shape[-1] - 1)


def _validate(
    robot_positions: Any,
    robot_weights: Any,
    source_particles: Any,
    source_weights: Any,
    sigma2: float,
    variance_floor: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(robot_positions, dtype=np.float64)
    w = np.asarray(robot_weights, dtype=np.float64)
    s = np.asarray(source_particles, dtype=np.float64)
    ws = np.asarray(source_weights, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"robot_positions must have shape (M_r, K, 2), got {x.shape}")
    m_r = x.shape[0]
    if w.shape != (m_r,):
        raise ValueError(f"robot_weights must have shape ({m_r},), got {w.shape}")
    if s.ndim != 3 or s.shape[0] != m_r or s.shape[2] != 2 or s.shape[1] < 1:
        raise ValueError(f"source_particles must have shape ({m_r}, M_s, 2), got {s.shape}")
    if ws.shape != s.shape[:2]:
        raise ValueError(f"source_weights must have shape {s.shape[:2]}, got {ws.shape}")
    for name, arr in (
        ("robot_positions", x),
        ("robot_weights", w),
        ("source_particles", s),
        ("source_weights", ws),
    ):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if np.any(w < 0):
        raise ValueError("robot_weights must be non-negative")
    if np.any(ws < 0):
        raise ValueError("source_weights must be non-negative")
    if not w.sum() > 0:
        raise ValueError("robot_weights are all zero")
    if np.any((w > 0) & ~(ws.sum(axis=1) > 0)):
        raise ValueError("source_weights are all zero for a robot particle of positive weight")
    if not (np.isfinite(variance_floor) and variance_floor > 0):
        raise ValueError(f"variance_floor must be positive, got {variance_floor}")
    if not (np.isfinite(sigma2) and sigma2 >= 0):
        raise ValueError(f"sigma2 must be non-negative, got {sigma2}")
    return x, w, s, ws


def _options(estimator_options: dict[str, Any]) -> dict[str, Any]:
    unknown = set(estimator_options) - set(DEFAULT_ESTIMATOR_OPTIONS)
    if unknown:
        raise TypeError(f"unknown estimator options: {sorted(unknown)}")
    opts = {**DEFAULT_ESTIMATOR_OPTIONS, **estimator_options}
    for name in ("n_robot", "n_outer", "n_draws", "chunk_elements"):
        if int(opts[name]) < 1:
            raise ValueError(f"{name} must be >= 1, got {opts[name]}")
    if int(opts["n_draws"]) % 2:
        raise ValueError(f"n_draws must be even (antithetic pairs), got {opts['n_draws']}")
    return opts


def _select_robots(
    x: np.ndarray, w: np.ndarray, s: np.ndarray, ws: np.ndarray, n_robot: int, merge: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Unique robot particles to evaluate and their weights in eq. (10) (summing to 1)."""
    w = w / w.sum()
    positive = np.flatnonzero(w > 0)
    if positive.size <= n_robot:
        idx, wt = positive, w[positive]
    else:
        picks = _systematic(w, n_robot)
        idx, counts = np.unique(picks, return_counts=True)
        wt = counts / n_robot
    if not merge or idx.size == 1:
        return idx, wt
    groups: dict[bytes, int] = {}
    keep: list[int] = []
    weights: list[float] = []
    for i, wi in zip(idx.tolist(), wt.tolist()):
        key = x[i].tobytes() + s[i].tobytes() + (ws[i] / ws[i].sum()).tobytes()
        g = groups.get(key)
        if g is None:
            groups[key] = len(keep)
            keep.append(i)
            weights.append(wi)
        else:
            weights[g] += wi
    return np.asarray(keep, dtype=np.intp), np.asarray(weights)


def _merge_sources(s: np.ndarray, ws: np.ndarray, merge: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: merged components ``(B, U, 2)``, weights ``(B, U)`` (0 = padding), counts ``(B,)``."""
    b, m = ws.shape
    ws = ws / ws.sum(axis=1, keepdims=True)
    zero = ws <= 0
    order = np.lexsort((s[..., 1], s[..., 0], zero), axis=-1)
    ss = np.take_along_axis(s, order[..., None], axis=1)
    ww = np.take_along_axis(ws, order, axis=1)
    valid = ww > 0
    if merge:
        new = np.ones((b, m), dtype=bool)
        new[:, 1:] = np.any(ss[:, 1:] != ss[:, :-1], axis=-1)
    else:
        new = np.ones((b, m), dtype=bool)
    new &= valid
    gid = np.cumsum(new, axis=1) - 1  # group index for valid entries
    counts = new.sum(axis=1)
    u = int(counts.max())
    flat = (np.arange(b)[:, None] * u + gid)[valid]
    merged_w = np.bincount(flat, weights=ww[valid], minlength=b * u).reshape(b, u)
    first_of_group = np.zeros((b, u), dtype=np.intp)  # padding repeats the first component
    rows, cols = np.nonzero(new)
    first_of_group[rows, gid[rows, cols]] = cols
    merged_s = np.take_along_axis(ss, first_of_group[..., None], axis=1)
    return merged_s, merged_w, counts


# --------------------------------------------------------------------------- core


def _points(
    cw: np.ndarray, counts: np.ndarray, n_outer: int, n_draws: int, k: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The outer sample design of each row: component index, weight and ``eps`` of every point.

    Returns ``pidx (B, P)``, ``pw (B, P)`` (each row sums to 1; 0 = padding) and
    ``eps (B, P, K)`` with ``P = n_outer * n_draws``. A row with more than ``n_outer``
    merged components gets ``n_outer`` systematic picks with ``n_draws`` points each; a
    row with ``c <= n_outer`` components gets every component with its exact weight
    and ``n_draws * (n_outer // c)`` points each (the unused budget goes to more draws).
    """
    b = cw.shape[0]
    p = n_outer * n_draws
    pidx = np.zeros((b, p), dtype=np.intp)
    pw = np.zeros((b, p))
    eps = np.zeros((b, p, k))
    many = counts > n_outer
    if np.any(many):
        picks = _systematic(cw[many], n_outer)  # (b', O)
        pidx[many] = np.repeat(picks, n_draws, axis=1)
        pw[many] = 1.0 / p
        eps[many] = _common_draws(n_outer, n_draws, k, seed).reshape(p, k)
    for c in np.unique(counts[~many]).tolist():
        rows = np.flatnonzero(~many & (counts == c))
        per = n_draws * (n_outer // c)
        q = c * per
        pidx[rows, :q] = np.repeat(np.arange(c), per)
        pw[rows, :q] = np.repeat(cw[rows, :c] / per, per, axis=1)
        eps[rows, :q] = _common_draws(c, per, k, seed).reshape(q, k)
    return pidx, pw, eps


def _batch(
    x: np.ndarray,
    comp: np.ndarray,
    cw: np.ndarray,
    pidx: np.ndarray,
    pw: np.ndarray,
    eps: np.ndarray,
    *,
    alpha0: float,
    alpha: float,
    sigma2: float,
    variance_floor: float,
    want_grad: bool,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-row I_i (B,) and dI_i/dx (B, K, 2) for the robot particles x (B, K, 2).

    ``comp`` (B, U, 2) are the merged source components, ``cw`` (B, U) their weights
    (zero for padding); ``pidx``, ``pw``, ``eps`` the outer design from :func:`_points`.
    """
    b, k, _ = x.shape
    u = comp.shape[1]
    p = pidx.shape[1]

    diff = x[:, None, :, :] - comp[:, :, None, :]  # (B, U, K, 2)
    r = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)  # (B, U, K)
    mu, var = range_mean_variance(r, alpha0, alpha, sigma2, variance_floor)
    valid = cw > 0
    logw = np.log(np.where(valid, cw, 1.0))  # 0 on padding; masked below
    h_w = -np.sum(cw * logw, axis=1)  # H(W_i)
    inv_v = 1.0 / var
    log_var = np.log(var)
    centre = np.sum(cw[..., None] * mu, axis=1)  # (B, K), a constant shift against round-off
    muc = mu - centre[:, None, :]  # (B, U, K)

    # sample points z = mu_j + sqrt(v_j) eps, j = pidx
    mu_p = np.take_along_axis(muc, pidx[..., None], axis=1)  # (B, P, K)
    var_p = np.take_along_axis(var, pidx[..., None], axis=1)
    sd_p = np.sqrt(var_p)
    zc = mu_p + sd_p * eps  # (B, P, K), centred

    # log(w_j N_j(z_p)) = lj - q_pj / 2, q_pj = sum_k (z_pk - mu_jk)^2 / v_jk, as one product
    feat_z = np.concatenate([zc * zc, zc], axis=2)  # (B, P, 2K)
    feat_c = np.concatenate([inv_v, -2.0 * muc * inv_v], axis=2)  # (B, U, 2K)
    lj = np.where(
        valid,
        logw - 0.5 * (np.sum(log_var + muc * muc * inv_v, axis=2) + k * LOG_2PI),
        -np.inf,
    )  # (B, U)
    big = np.matmul(feat_z, feat_c.transpose(0, 2, 1))  # (B, P, U)
    big *= -0.5
    big += lj[:, None, :]
    mx = np.max(big, axis=2, keepdims=True)
    big -= mx
    # exp(-700) ~ 1e-304 is already negligible against the max term (1); clipping keeps
    # numpy's exp off its very slow underflow path (10x slower on broad beliefs)
    np.maximum(big, -700.0, out=big)
    np.exp(big, out=big)
    tot = np.sum(big, axis=2)  # (B, P)
    logp = mx[..., 0] + np.log(tot)  # log p_i(z_p)

    # -log gamma_j(z_p) for the point's own component, the own density in closed form
    logn_own = -0.5 * (np.sum(np.log(var_p) + eps * eps, axis=2) + k * LOG_2PI)
    logw_p = np.take_along_axis(logw, pidx, axis=1)
    t = np.sum(pw * (logp - logw_p - logn_own), axis=1)  # (B,)
    mi = h_w - t
    if not want_grad:
        return mi, None

    big /= tot[..., None]  # responsibilities gamma_pj (B, P, U)
    # g_pk = d log p / d z_pk = -sum_j gamma_pj (z_pk - mu_jk) / v_jk
    a = np.matmul(big, np.concatenate([inv_v, muc * inv_v], axis=2))  # (B, P, 2K)
    g = a[..., k:] - zc * a[..., :k]  # (B, P, K)
    big *= pw[..., None]  # Gamma_pj = pw_p gamma_pj
    ones = np.ones((b, p, 1))
    mom = np.matmul(big.transpose(0, 2, 1), np.concatenate([ones, zc, zc * zc], axis=2))  # (B, U, 1+2K)
    g1 = mom[..., :1]
    gz = mom[..., 1 : 1 + k]
    gzz = mom[..., 1 + k :]
    # dT/dmu, dT/dvar through the mixture density at fixed z ...
    dt_mu = (gz - muc * g1) * inv_v
    dt_var = 0.5 * ((gzz - 2.0 * muc * gz + muc * muc * g1) * inv_v - g1) * inv_v
    # ... through the points z = mu_j + sqrt(v_j) eps, and the own log-density -log N_j(z(eps))
    gw = g * pw[..., None]
    p_mu = gw  # (B, P, K)
    p_var = gw * eps / (2.0 * sd_p) + 0.5 * pw[..., None] / var_p
    flat = (np.arange(b)[:, None] * u + pidx).ravel()
    for kk in range(k):
        dt_mu[..., kk] += np.bincount(flat, weights=p_mu[..., kk].ravel(), minlength=b * u).reshape(b, u)
        dt_var[..., kk] += np.bincount(flat, weights=p_var[..., kk].ravel(), minlength=b * u).reshape(b, u)
    # chain to r, then to x; I = H(W) - T
    floored = r * sigma2 <= variance_floor
    dr = -(alpha * dt_mu + np.where(floored, 0.0, sigma2) * dt_var)  # (B, U, K)
    dr = np.where(valid[..., None] & (r > 0), dr / np.where(r > 0, r, 1.0), 0.0)
    grad = np.einsum("buk,bukd->bkd", dr, diff)
    return mi, grad


def _evaluate(
    robot_positions: Any,
    robot_weights: Any,
    source_particles: Any,
    source_weights: Any,
    alpha0: float,
    alpha: float,
    sigma2: float,
    variance_floor: float,
    estimator_options: dict[str, Any],
    want_grad: bool,
) -> tuple[float, np.ndarray | None]:
    x, w, s, ws = _validate(robot_positions, robot_weights, source_particles, source_weights, sigma2, variance_floor)
    opts = _options(estimator_options)
    n_outer, n_draws = int(opts["n_outer"]), int(opts["n_draws"])
    merge = bool(opts["merge_duplicates"])
    m_r, k, _ = x.shape
    seed = int(opts["seed"])
    idx, wt = _select_robots(x, w, s, ws, int(opts["n_robot"]), merge)
    comp, cw, counts = _merge_sources(s[idx], ws[idx], merge)

    # chunks of robot particles so that points x components stays below chunk_elements
    per_row = max(1, n_outer * n_draws * comp.shape[1])
    rows = max(1, int(opts["chunk_elements"]) // per_row)
    total = 0.0
    grad = np.zeros_like(x) if want_grad else None
    for start in range(0, idx.size, rows):
        sl = slice(start, start + rows)
        nb = int(counts[sl].max())
        pidx, pw, eps = _points(cw[sl, :nb], counts[sl], n_outer, n_draws, k, seed)
        mi_b, g_b = _batch(
            x[idx[sl]],
            comp[sl, :nb],
            cw[sl, :nb],
            pidx,
            pw,
            eps,
            alpha0=float(alpha0),
            alpha=float(alpha),
            sigma2=float(sigma2),
            variance_floor=float(variance_floor),
            want_grad=want_grad,
        )
        total += float(np.dot(wt[sl], mi_b))
        if want_grad:
            grad[idx[sl]] += wt[sl, None, None] * g_b
    return total, grad


# --------------------------------------------------------------------------- public


def mutual_information(
    robot_positions: np.ndarray,
    robot_weights: np.ndarray,
    source_particles: np.ndarray,
    source_weights: np.ndarray,
    *,
    alpha0: float = 0.0,
    alpha: float = 1.0,
    sigma2: float = 0.1,
    variance_floor: float = 0.01,
    **estimator_options: Any,
) -> float:
    """Predicted mutual information (eq. 10) between the source and the next K source ranges, in nats.

    Args:
        robot_positions: (M_r, K, 2) predicted robot positions x^(i) + c (eq. 11), one
            joint hypothesis per robot particle.
        robot_weights: (M_r,) non-negative robot particle weights w^(i) (normalised here).
        source_particles: (M_r, M_s, 2) source particles x0^(i,j) of each robot particle.
        source_weights: (M_r, M_s) non-negative source weights w^(i,j) (normalised per row).
        alpha0, alpha, sigma2, variance_floor: range model of eq. (1), see
            :func:`slass_env.models.range_mean_variance`.
        **estimator_options: ``n_robot``, ``n_outer``, ``n_draws``, ``seed``,
            ``chunk_elements``, ``merge_duplicates``; see the module docstring and
            :data:`DEFAULT_ESTIMATOR_OPTIONS`.

    Returns:
        The estimate of ``sum_i w^(i) [H(p_i(z)) - sum_j w^(i,j) H(z | j)]``, a
        deterministic function of the inputs.

    Raises:
        ValueError: naming the argument, on a shape mismatch, non-finite or negative
            values, or all-zero weights.
    """
    value, _ = _evaluate(
        robot_positions,
        robot_weights,
        source_particles,
        source_weights,
        alpha0,
        alpha,
        sigma2,
        variance_floor,
        estimator_options,
        want_grad=False,
    )
    return value


def mutual_information_and_gradient(
    robot_positions: np.ndarray,
    robot_weights: np.ndarray,
    source_particles: np.ndarray,
    source_weights: np.ndarray,
    *,
    alpha0: float = 0.0,
    alpha: float = 1.0,
    sigma2: float = 0.1,
    variance_floor: float = 0.01,
    **estimator_options: Any,
) -> tuple[float, np.ndarray]:
    """Eq. (10) as in :func:`mutual_information` and its analytic gradient.

    Returns:
        ``(I, grad)`` with ``grad`` (M_r, K, 2) = dI / d robot_positions, the exact
        derivative of the returned estimate (the sample points are reparameterised, so
        it agrees with finite differences of :func:`mutual_information`). Robot
        particles the estimator did not select have zero gradient. For controls ``c``
        applied to every robot particle (eq. 11), ``dI/dc_k = grad[:, k].sum(axis=0)``.
    """
    value, grad = _evaluate(
        robot_positions,
        robot_weights,
        source_particles,
        source_weights,
        alpha0,
        alpha,
        sigma2,
        variance_floor,
        estimator_options,
        want_grad=True,
    )
    assert grad is not None
    return value, grad
