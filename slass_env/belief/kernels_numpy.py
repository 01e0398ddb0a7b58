"""Readable numpy twins of the compiled kernels of :mod:`slass_env.belief.kernels`.

Same arguments, same results up to floating-point round-off (``tests/test_kernels.py``
holds each pair together); written the obvious way, with whole-array numpy operations.
They are the documentation of what each kernel computes, and a fallback to read when a
kernel is in doubt; the filters run the compiled ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.geometry import distances, farthest_corner_distance
from ..model.range_model import RangeModel
from .likelihood import RobustLikelihood, normalise_log, robust_range_terms
from .resampling import systematic_resample_rows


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
) -> None:
    """``acc -= sum_k kept (log var + (z_k - mean)^2 / var)`` (eq. 1), from ``acc = 0`` with
    ``zero``, as :func:`slass_env.belief.likelihood.accumulate_range_loglik` (:func:`kernels.source_loglik`)."""
    if zero:
        acc[...] = 0.0
    model = RangeModel(alpha0, alpha, sigma_z2, floor)
    env = np.arange(acc.shape[0]) // rows_per_env
    for k in range(rx.shape[1]):
        dist = np.hypot(sx - rx[:, k : k + 1], sy - ry[:, k : k + 1])
        mean, var = model.mean_variance(dist)
        terms = np.log(var) + (z[env, k : k + 1] - mean) ** 2 / var
        acc -= np.where(keep[env, k : k + 1], terms, 0.0)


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
) -> None:
    """``acc -= sum_k kept (-2 log p(z_k | dist) - log 2 pi)`` of the robust likelihood
    (:func:`~slass_env.belief.likelihood.robust_range_terms`), from ``acc = 0`` with ``zero``,
    as :func:`kernels.source_loglik_robust`."""
    if zero:
        acc[...] = 0.0
    model = RangeModel(alpha0, alpha, sigma_z2, floor)
    robust = RobustLikelihood(eps, outlier_range)
    env = np.arange(acc.shape[0]) // rows_per_env
    for k in range(rx.shape[1]):
        dist = np.hypot(sx - rx[:, k : k + 1], sy - ry[:, k : k + 1])
        terms = robust_range_terms(z[env, k : k + 1], dist, model, robust)
        acc -= np.where(keep[env, k : k + 1], terms, 0.0)


def normalise_rows(a: np.ndarray, b: np.ndarray, scale: float, out_log: np.ndarray, out_lin: np.ndarray) -> np.ndarray:
    """Rows of ``a + scale * b`` normalised in the log domain (:func:`normalise_log`), as
    :func:`kernels.normalise_rows`."""
    v = a + scale * b
    out, lse = normalise_log(v, axis=1)
    good = np.isfinite(lse) & ~np.any(np.isnan(v) | np.isposinf(v), axis=1)
    lse = np.where(good, lse, -np.inf)
    out_log[...] = np.where(good[:, None], out, v)
    out_lin[...] = np.where(good[:, None], np.exp(out), 0.0)
    return lse


def systematic_rows(w: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
    """``out[r]`` = systematic indices of ``w[r]`` with the uniform ``u[r]`` (:func:`systematic_resample_rows`)."""
    out[...] = systematic_resample_rows(w, _Fixed(u))  # type: ignore[arg-type]  # _Fixed: a Generator's random()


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
) -> None:
    """Each new row's source set, then one gather, and the estimate of the new particles
    of weight ``w`` and their log weights ``log_s`` when ``w > 0`` (:func:`kernels.rbpf_resample`)."""
    n_env, m_r = a.shape
    new_robots[...] = np.take_along_axis(robots, a[:, :, None, None], axis=1)
    m_s = w_s.shape[2]
    b = np.broadcast_to(np.arange(m_s), (n_env, m_r, m_s)).copy()
    for n in range(n_env):
        rows = np.flatnonzero(do_s[n])
        sub = b[n, rows]
        systematic_rows(w_s[n, a[n, rows]], u_s[n, rows], sub)
        b[n, rows] = sub
    envs = np.arange(n_env)[:, None, None]
    new[...] = old[:, envs, a[:, :, None], b]
    if w > 0:
        log_ws[...] = log_s
        for e in range(n_env):
            pts = new[:, e].reshape(2, -1).T
            mean[e], cov[e] = weighted_mean_cov(pts, np.full(pts.shape[0], w))


def moments(
    sx: np.ndarray, sy: np.ndarray, log_wr: np.ndarray, log_ws: np.ndarray, mean: np.ndarray, cov: np.ndarray
) -> None:
    """Weighted mean (N, 2) and covariance (N, 2, 2) of the source particles (:func:`weighted_mean_cov`)."""
    w = np.exp(log_wr)[:, :, None] * np.exp(log_ws)
    for e in range(w.shape[0]):
        pts = np.stack([sx[e].ravel(), sy[e].ravel()], axis=-1)
        mean[e], cov[e] = weighted_mean_cov(pts, w[e].ravel())


def robot_moments(points: np.ndarray, log_w: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:
    """Weighted mean (N, K, 2) and covariance (N, K, 2, 2) of each robot (:func:`weighted_mean_cov`)."""
    for e in range(points.shape[0]):
        mean[e], cov[e] = weighted_mean_cov(points[e], np.exp(log_w[e]))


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
) -> None:
    """The gate's farthest-corner (N, K) and pair (N, P) distances (:func:`kernels.gate_bounds`)."""
    r_src[...] = farthest_corner_distance(robots, (x0, y0, x1, y1)).max(axis=1)
    if len(k1):
        r_rr[...] = distances(robots[:, :, k1], robots[:, :, k2]).max(axis=1)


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
    """:func:`predict_particles` for each env n in ``envs`` with ``rngs[n]``."""
    for n in envs:
        predict_particles(rngs[n], robots[n], controls[n], moving[n], sigma_c, sources[n], sigma_s)


def standard_normals(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.standard_normal(out.shape)`` (:func:`kernels.standard_normals`)."""
    out[...] = rng.standard_normal(out.shape)


def normals_batch(rngs: Sequence[np.random.Generator], envs: np.ndarray, out: np.ndarray) -> None:
    """``out[j] = rngs[envs[j]].standard_normal(out[j].shape)`` (:func:`kernels.normals_batch`)."""
    for j, n in enumerate(envs):
        standard_normals(rngs[n], out[j])


def draw_uniforms(rngs: Sequence[np.random.Generator], counts: np.ndarray, out: np.ndarray) -> None:
    """``out[n, :counts[n]] = rngs[n].random(counts[n])``."""
    for n, c in enumerate(counts):
        out[n, :c] = rngs[n].random(c)


def predict_particles(
    rng: np.random.Generator,
    robots: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    sigma_c: float,
    source: np.ndarray,
    sigma_s: float,
) -> None:
    """eq. (4) on the robot particles and the source jitter, in place, drawn as the kernel draws."""
    noise = rng.standard_normal(robots.shape) * sigma_c
    noise *= moving[:, None]
    robots[...] = robots + controls + noise
    if sigma_s > 0:
        source += rng.standard_normal(source.shape) * sigma_s


def weighted_mean_cov(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and covariance of ``points (N, ..., 2)`` with normalised ``weights (N,)``.

    Returns ``mean (..., 2)`` and ``cov (..., 2, 2)``.
    """
    mean = np.einsum("n,n...->...", weights, points)
    d = points - mean
    cov = np.einsum("n,n...i,n...j->...ij", weights, d, d)
    return mean, cov


class _Fixed:
    """A stand-in generator whose ``random(shape)`` returns the given uniforms (one per row)."""

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def random(self, shape=None):
        return self.u.reshape(shape) if shape is not None else float(self.u)
