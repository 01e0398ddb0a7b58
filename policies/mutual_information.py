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


def _common_draws(n_outer: int, n_draws: int, num_robots: int, seed: int) -> np.ndarray:
    """The fixed standard-normal table ``(n_outer, n_draws, K)``, antithetic in the draws."""
    key = (n_outer, n_draws, num_robots, seed)
    eps = _EPS_CACHE.get(key)
    if eps is None:
        half = np.random.default_rng(seed).standard_normal((n_outer, n_draws // 2, num_robots))
        eps = np.concatenate([half, -half], axis=1)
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


def _batch(
    x: np.ndarray,
    comp: np.ndarray,
    cw: np.ndarray,
    counts: np.ndarray,
    *,
    alpha0: float,
    alpha: float,
    sigma2: float,
    variance_floor: float,
    n_outer: int,
    eps_table: np.ndarray,
    want_grad: bool,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-row I_i (B,) and dI_i/dx (B, K, 2) for robot particles x (B, K, 2).

    ``comp`` (B, U, 2) are the merged source components, ``cw`` (B, U) their weights
    (zero for padding), ``counts`` the number of real components per row.
    """
    b, k, _ = x.shape
    u = comp.shape[1]
    n_draws = eps_table.shape[1]

    diff = x[:, None, :, :] - comp[:, :, None, :]  # (B, U, K, 2)
    r = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)  # (B, U, K)
    mu, var = range_mean_variance(r, alpha0, alpha, sigma2, variance_floor)
    valid = cw > 0
    logw = np.where(valid, np.log(np.where(valid, cw, 1.0)), -np.inf)
    h_w = -np.sum(np.where(valid, cw * np.where(valid, logw, 0.0), 0.0), axis=1)  # H(W_i)

    # outer components and their weights (B, O)
    if u <= n_outer:
        n_o = u
        oidx = np.broadcast_to(np.arange(u), (b, u))
        ow = cw
    else:
        n_o = n_outer
        exact = counts <= n_outer
        oidx = np.empty((b, n_o), dtype=np.intp)
        ow = np.empty((b, n_o))
        if np.any(~exact):
            oidx[~exact] = _systematic(cw[~exact], n_o)
            ow[~exact] = 1.0 / n_o
        if np.any(exact):
            oidx[exact] = np.arange(n_o)
            ow[exact] = np.where(np.arange(n_o) < counts[exact, None], cw[exact, :n_o], 0.0)
    eps = eps_table[:n_o]  # (O, S, K)
    mu_o = np.take_along_axis(mu, oidx[..., None], axis=1)  # (B, O, K)
    var_o = np.take_along_axis(var, oidx[..., None], axis=1)
    sd_o = np.sqrt(var_o)
    centre = np.sum(cw[..., None] * mu, axis=1)  # (B, K), a constant shift for round-off
    zc = (mu_o - centre[:, None, :])[:, :, None, :] + sd_o[:, :, None, :] * eps  # (B, O, S, K)
    p = n_o * n_draws
    zc = zc.reshape(b, p, k)
    muc = mu - centre[:, None, :]  # (B, U, K)
    inv_v = 1.0 / var

    # q_pj = sum_k (z_pk - mu_jk)^2 / v_jk as one batched product
    feat_z = np.concatenate([zc * zc, zc], axis=2)  # (B, P, 2K)
    feat_c = np.concatenate([inv_v, -2.0 * muc * inv_v], axis=2)  # (B, U, 2K)
    const = np.sum(muc * muc * inv_v, axis=2)  # (B, U)
    logn_const = -0.5 * (np.sum(np.log(var), axis=2) + k * LOG_2PI)  # (B, U)
    lj = logw + logn_const - 0.5 * const  # (B, U), -inf for padding
    big = np.matmul(feat_z, feat_c.transpose(0, 2, 1))  # (B, P, U)
    big *= -0.5
    big += lj[:, None, :]
    mx = np.max(big, axis=2, keepdims=True)
    big -= mx
    np.exp(big, out=big)
    tot = np.sum(big, axis=2)  # (B, P)
    logp = mx[..., 0] + np.log(tot)

    eps_p = np.broadcast_to(eps, (b, n_o, n_draws, k)).reshape(b, p, k)
    logn_own = -0.5 * (np.sum(np.log(var_o), axis=2)[:, :, None] + k * LOG_2PI + np.sum(eps * eps, axis=2)[None])
    logw_o = np.take_along_axis(np.where(valid, logw, 0.0), oidx, axis=1)
    neg_log_gamma = logp.reshape(b, n_o, n_draws) - logw_o[..., None] - logn_own  # (B, O, S)
    uo = ow / n_draws  # weight of each point, (B, O)
    t = np.sum(uo * np.sum(neg_log_gamma, axis=2), axis=1)
    mi = h_w - t
    if not want_grad:
        return mi, None

    # responsibilities gamma_pj, weighted by the point weights
    big /= tot[..., None]  # gamma (B, P, U)
    up = np.repeat(uo, n_draws, axis=1)  # (B, P)
    # g_pk = d log p / d z_pk = -sum_j gamma (z_pk - mu_jk) / v_jk
    a = np.matmul(big, np.concatenate([inv_v, muc * inv_v], axis=2))  # (B, P, 2K)
    g = -(zc * a[..., :k] - a[..., k:])  # (B, P, K)
    big *= up[..., None]  # Gamma (B, P, U)
    ones = np.ones((b, p, 1))
    mom = np.matmul(big.transpose(0, 2, 1), np.concatenate([ones, zc, zc * zc], axis=2))  # (B, U, 1+2K)
    g1 = mom[..., :1]
    gz = mom[..., 1 : 1 + k]
    gzz = mom[..., 1 + k :]
    # dT/dmu, dT/dvar through the mixture density (explicit dependence)
    dt_mu = (gz - muc * g1) * inv_v
    dt_var = 0.5 * ((gzz - 2.0 * muc * gz + muc * muc * g1) * inv_v * inv_v - g1 * inv_v)
    # ... and through the sample points z = mu_o + sd_o * eps and the own log-density
    gu = (g * up[..., None]).reshape(b, n_o, n_draws, k)
    o_mu = gu.sum(axis=2)  # (B, O, K)
    o_var = np.sum(gu * eps, axis=2) / (2.0 * sd_o) + (0.5 * ow / 1.0)[..., None] / var_o
    flat = (np.arange(b)[:, None] * u + oidx).ravel()
    for kk in range(k):
        dt_mu[..., kk] += np.bincount(flat, weights=o_mu[..., kk].ravel(), minlength=b * u).reshape(b, u)
        dt_var[..., kk] += np.bincount(flat, weights=o_var[..., kk].ravel(), minlength=b * u).reshape(b, u)
    # chain to r, then to x; I = H(W) - T
    floored = r * sigma2 <= variance_floor
    dr = -(alpha * dt_mu + np.where(floored, 0.0, sigma2) * dt_var)  # (B, U, K)
    dr = np.where(valid[..., None], dr, 0.0)
    safe_r = np.where(r > 0, r, 1.0)
    unit = np.where((r > 0)[..., None], diff / safe_r[..., None], 0.0)  # (B, U, K, 2)
    grad = np.einsum("buk,bukd->bkd", dr, unit)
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
    eps_table = _common_draws(n_outer, n_draws, k, int(opts["seed"]))
    idx, wt = _select_robots(x, w, s, ws, int(opts["n_robot"]), merge)
    comp, cw, counts = _merge_sources(s[idx], ws[idx], merge)

    # chunks of robot particles so that points x components stays below chunk_elements
    per_row = max(1, min(n_outer, comp.shape[1]) * n_draws * comp.shape[1])
    rows = max(1, int(opts["chunk_elements"]) // per_row)
    total = 0.0
    grad = np.zeros_like(x) if want_grad else None
    for start in range(0, idx.size, rows):
        sl = slice(start, start + rows)
        nb = int(counts[sl].max())
        mi_b, g_b = _batch(
            x[idx[sl]],
            comp[sl, :nb],
            cw[sl, :nb],
            counts[sl],
            alpha0=float(alpha0),
            alpha=float(alpha),
            sigma2=float(sigma2),
            variance_floor=float(variance_floor),
            n_outer=n_outer,
            eps_table=eps_table,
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
