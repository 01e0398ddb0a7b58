"""The fixed quasi-random tables of standard-normal draws of the mutual-information Monte Carlo (eq. 10).

:mod:`policies.mi.objective` evaluates eq. (10) at sample points
``z = mean + sqrt(var) * eps`` of the Gaussian range components of eq. (1). The ``eps``
come from here: one fixed, stratified, antithetic table per robot slot (the rank of a
robot particle in the selection of :mod:`policies.mi.selection`), so the same inputs give
the same bits and the estimate is a smooth function of the robot positions (common random
numbers).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.special import chdtr, chdtri, ndtri

__all__ = ["common_draws", "draw_table", "draw_tables"]


def radical_inverse(n: np.ndarray, base: int) -> np.ndarray:
    """Van der Corput radical inverse of the integers ``n`` in ``base``."""
    n = n.copy()
    out = np.zeros(n.shape)
    f = 1.0 / base
    while np.any(n > 0):
        out += f * (n % base)
        n //= base
        f /= base
    return out


def odd_primes(n: int) -> list[int]:
    """The first ``n`` odd primes (Halton bases of the directions)."""
    out: list[int] = []
    c = 3
    while len(out) < n:
        if all(c % p for p in out if p * p <= c):
            out.append(c)
        c += 2
    return out


def common_draws(n_outer: int, n_draws: int, num_robots: int, seed: int, slot: int) -> np.ndarray:
    """:func:`draw_table`, cached when small (the default budgets use a few kB per table)."""
    if n_outer * n_draws * num_robots <= 65536:
        return _cached_draw_table(n_outer, n_draws, num_robots, seed, slot)
    return draw_table(n_outer, n_draws, num_robots, seed, slot)


@functools.lru_cache(maxsize=64)
def draw_tables(n_outer: int, n_draws: int, num_robots: int, seed: int, n_slots: int) -> np.ndarray:
    """The tables of slots ``0 .. n_slots - 1`` stacked, ``(n_slots, n_outer, n_draws, K)`` (cached, read-only)."""
    out = np.stack([common_draws(n_outer, n_draws, num_robots, seed, slot) for slot in range(n_slots)])
    out.setflags(write=False)
    return out


def _stratified_radii(k: int, n_pts: int, shift: float) -> np.ndarray:
    """Radii of ``n_pts`` points: one per equal-probability stratum of chi_K, in rotated van der Corput order.

    Stratum ``i`` is represented by the radius whose square is the conditional mean of
    ``rho^2 ~ chi2_K`` in it, using ``E[rho^2 1{rho^2 < c}] = K F_{K+2}(c)``.
    """
    edges = chdtri(k, 1.0 - np.arange(n_pts + 1) / n_pts)  # chi2_k quantiles of i / N
    edges[0] = 0.0
    cdf2 = chdtr(k + 2, edges[:-1])
    cdf2 = np.append(cdf2, 1.0)
    rho = np.sqrt(np.maximum(k * np.diff(cdf2) * n_pts, 0.0))
    levels = (radical_inverse(np.arange(n_pts), 2) + shift) % 1.0
    rank = np.empty(n_pts, dtype=np.intp)
    rank[np.argsort(levels, kind="stable")] = np.arange(n_pts)
    return rho[rank]


def _halton_directions(k: int, n_pts: int, shifts: np.ndarray) -> np.ndarray:
    """Unit directions ``(n_pts, K)``: a Halton sequence in bases 3, 5, 7, ..., shifted modulo 1
    by ``shifts`` (Cranley-Patterson), through the normal quantile; +1 for K = 1."""
    if k == 1:
        return np.ones((n_pts, 1))
    n = np.arange(1, n_pts + 1)
    u = np.stack([(radical_inverse(n, b) + sh) % 1.0 for b, sh in zip(odd_primes(k), shifts)], axis=-1)
    g = ndtri(np.clip(u, 1e-12, 1.0 - 1e-12))
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def draw_table(n_outer: int, n_draws: int, num_robots: int, seed: int, slot: int) -> np.ndarray:
    """The fixed standard-normal table ``(n_outer, n_draws, K)`` of one robot slot, antithetic.

    A stratified spherical-radial design of ``N = n_outer * n_draws / 2`` points
    ``eps = rho * d``, each paired with ``-eps``:

    * radii: the chi_K distribution is cut into ``N`` equal-probability strata and
      stratum ``i`` is represented by the radius whose square is the conditional mean
      of ``rho^2`` in it (so ``mean |eps|^2 = K`` exactly and the tails are
      represented; plain inverse-CDF quasi-random points under-represent the tails
      with few points, which biases the estimate high);
    * the strata are assigned to the points in the order of a van der Corput sequence
      rotated modulo 1 by a per-slot offset, so that any prefix of slots (used when a
      belief has fewer than ``n_outer`` merged components) still spans the radii;
    * directions: a Halton sequence in bases 3, 5, 7, ..., rotated modulo 1 by a
      per-slot Cranley-Patterson shift, mapped through the normal quantile function
      and normalised (uniform on the sphere); for K = 1 the direction is +1 (the
      antithetic pair gives -1);
    * for K > 1 the table is then whitened (symmetric square root of its second-moment
      matrix), so that ``mean(eps eps^T) = I`` exactly.

    The per-slot offsets come from ``numpy.random.default_rng([seed, slot])``: each robot
    slot of the selection gets its own table, so the small quadrature error of the
    tables averages out over the robot particles instead of adding up.
    """
    k = num_robots
    half = n_draws // 2
    n_pts = n_outer * half
    shifts = np.random.default_rng([seed, slot]).random(k + 1)
    pts = _stratified_radii(k, n_pts, shifts[0])[:, None] * _halton_directions(k, n_pts, shifts[1:])
    if k > 1 and n_pts >= k:
        evals, evecs = np.linalg.eigh(pts.T @ pts / n_pts)
        if evals.min() > 1e-12:
            pts = pts @ (evecs / np.sqrt(evals)) @ evecs.T
    half_eps = pts.reshape(n_outer, half, k)
    eps = np.concatenate([half_eps, -half_eps], axis=1)
    eps.setflags(write=False)
    return eps


_cached_draw_table = functools.lru_cache(maxsize=4096)(draw_table)
