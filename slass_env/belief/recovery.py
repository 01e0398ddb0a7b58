"""Recovery from a run-away source estimate (``SLASSConfig(source_recovery=True)``, beyond the paper).

The failure it answers: the source particles collapse onto a wrong spot that moves with
the robots, and the 0.1 m^2 jitter cannot bring them back. Two pieces, both pure functions
over a batch of envs (the filter calls them, :meth:`BatchedParticleBelief._recover`):

* :func:`innovation_statistic`, the consistency check of the cycle's source ranges
  against the prior belief: d = mean_k e_k^2 / S_k (see the function);
* :func:`range_posterior_points`, points where the latest ranges put the source, drawn
  from one env's generator (only called when the check fires).
"""

from __future__ import annotations

import numpy as np

from ..model.range_model import RangeModel

#: Candidates drawn per re-injection, at least (the points kept are resampled from them).
RECOVERY_POOL = 20_000


def innovation_statistic(
    z_src: np.ndarray,
    keep: np.ndarray,
    robot_mean: np.ndarray,
    robot_cov: np.ndarray,
    source_mean: np.ndarray,
    source_cov: np.ndarray,
    model: RangeModel,
) -> np.ndarray:
    """(N,) mean normalised squared innovation of the kept source ranges, 0 where none is kept.

    ``z_src, keep (N, K)``, ``robot_mean (N, K, 2)``, ``robot_cov (N, K, 2, 2)``,
    ``source_mean (N, 2)``, ``source_cov (N, 2, 2)``. With r_k = ||s - x_k|| and the unit
    vector g_k = (s - x_k) / r_k: e_k = z_k - (alpha0 + alpha r_k),
    S_k = var(r_k) + alpha^2 g_k^T (Sigma_s + Sigma_k) g_k (var of eq. 1 with its floor),
    d = mean over the kept k of e_k^2 / S_k (the belief's own spread is in S_k, so a
    diffuse belief is never inconsistent; a confident wrong one is).
    """
    d = source_mean[:, None, :] - robot_mean  # (N, K, 2)
    r = np.hypot(d[..., 0], d[..., 1])
    g = d / np.maximum(r, 1e-12)[..., None]
    cov = source_cov[:, None] + robot_cov  # (N, K, 2, 2)
    spread = np.einsum("nki,nkij,nkj->nk", g, cov, g)
    mean, var = model.mean_variance(r)
    s = var + model.alpha**2 * spread
    e = np.where(keep, z_src, mean) - mean
    used = keep.sum(axis=1)
    return np.where(keep, e * e / s, 0.0).sum(axis=1) / np.maximum(used, 1)


def range_posterior_points(
    rng: np.random.Generator,
    z_src: np.ndarray,
    keep: np.ndarray,
    robot_mean: np.ndarray,
    robot_cov: np.ndarray,
    model: RangeModel,
    area: tuple[float, float, float, float],
    count: int,
) -> np.ndarray | None:
    """``count`` points (count, 2) from the source's posterior given one env's ranges, or ``None``.

    ``z_src, keep (K,)``, ``robot_mean (K, 2)``, ``robot_cov (K, 2, 2)``. A uniform prior on
    ``area``; the kept range of robot a, the shortest, gives the proposal: a ring around
    x_a, angle U(0, 2 pi), radius (z_a - alpha0) / alpha + N(0, var(z_a) / alpha^2 +
    tr(Sigma_a) / 2). Candidates outside the area are dropped; the others are weighted by
    the other kept robots' likelihoods N(z_k; alpha0 + alpha ||p - x_k||, var + alpha^2
    tr(Sigma_k) / 2) and ``count`` of them drawn with replacement in proportion. ``None``
    when no range is kept or no candidate falls in the area. Draws, in order: the angles,
    the radial noise (both ``max(RECOVERY_POOL, 4 count)``), ``count`` uniforms.
    """
    kept = np.flatnonzero(keep)
    if kept.size == 0:
        return None
    a = kept[np.argmin(z_src[kept])]
    m = max(RECOVERY_POOL, 4 * count)
    r_a = max((z_src[a] - model.alpha0) / model.alpha, 0.0)
    _, var_a = model.mean_variance(np.float64(r_a))
    sd = np.sqrt(var_a / model.alpha**2 + 0.5 * np.trace(robot_cov[a]))
    theta = rng.uniform(0.0, 2.0 * np.pi, m)
    radius = np.abs(r_a + sd * rng.standard_normal(m))
    pts = robot_mean[a] + radius[:, None] * np.stack((np.cos(theta), np.sin(theta)), axis=-1)
    x0, y0, x1, y1 = area
    inside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    pts = pts[inside]
    if pts.shape[0] == 0:
        return None
    log_w = np.zeros(pts.shape[0])
    for k in kept:
        if k == a:
            continue
        r = np.hypot(pts[:, 0] - robot_mean[k, 0], pts[:, 1] - robot_mean[k, 1])
        mean, var = model.mean_variance(r)
        var = var + model.alpha**2 * 0.5 * np.trace(robot_cov[k])
        log_w += -0.5 * (np.log(var) + (z_src[k] - mean) ** 2 / var)
    w = np.exp(log_w - log_w.max())
    c = np.cumsum(w)
    idx = np.searchsorted(c, rng.random(count) * c[-1], side="right")
    return pts[np.minimum(idx, pts.shape[0] - 1)]


def inject(particles: np.ndarray, log_weights: np.ndarray, points: np.ndarray, count: int) -> None:
    """Replace, in every set of ``particles (R, S, 2)``, the ``count`` lowest-weighted particles
    (stable order) by the next ``count`` rows of ``points (R * count, 2)``, in place.

    The injected particles of a set share the weight share ``count / S``; the others are
    rescaled to ``1 - count / S`` (with ``count = S`` the set is all new, uniform).
    ``log_weights (R, S)`` are normalised per set, and stay so.
    """
    r, s = log_weights.shape
    idx = np.argsort(log_weights, axis=1, kind="stable")[:, :count]
    rows = np.arange(r)[:, None]
    particles[rows, idx] = points.reshape(r, count, 2)
    share = count / s
    old = log_weights.copy()
    old[rows, idx] = -np.inf
    top = old.max(axis=1, keepdims=True)
    if count < s:
        lse = top + np.log(np.exp(old - top).sum(axis=1, keepdims=True))
        log_weights[:] = old - lse + np.log1p(-share)
    log_weights[rows, idx] = np.log(share / count)
