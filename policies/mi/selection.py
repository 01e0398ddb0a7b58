"""The deterministic subsample on which the mutual-information Monte Carlo evaluates eq. (10).

:mod:`policies.mi.objective` does not evaluate every particle of the belief. This
module chooses, from the weights and the source particles only (never from the robot
positions, so the estimate stays a smooth function of them):

* the robot particles evaluated, by systematic selection with a fixed offset
  (:func:`select_robots`, with :func:`slass_env.belief.resampling.systematic_select`);
* per selected robot particle, the merged source components (exact duplicates summed,
  zero weights dropped), in Z-order (Morton) along the row's bounding box
  (:func:`merge_sources`);
* the components that carry sample points and the standard-normal draws of each point
  (:func:`outer_points`, the draws from :mod:`policies.mi.draws`).

:func:`sample_design` makes all three choices at once, as a :class:`Design`: it depends
on the weights and source particles only, so one design serves every evaluation of
eq. (10) at other robot positions (the controller's ascent, eq. 11).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from slass_env.belief.resampling import systematic_picks, systematic_select

from .draws import common_draws, draw_tables

__all__ = [
    "Design",
    "merge_sources",
    "merge_sources_numba",
    "outer_points",
    "outer_points_numba",
    "sample_design",
    "select_robots",
    "select_robots_numba",
]


def select_robots(w: np.ndarray, n_robot: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robot particles to evaluate: indices, weights in eq. (10) (summing to 1), slots.

    The slot of a particle (which fixes its table of draws) is its rank among the
    positive-weight particles when all are used, else the first systematic pick that
    selected it. Both depend on the weights only.
    """
    w = w / w.sum()
    positive = np.flatnonzero(w > 0)
    if positive.size <= n_robot:
        return positive, w[positive], np.arange(positive.size)
    idx, counts = systematic_select(w, n_robot, normalise=True)
    first = np.cumsum(counts) - counts  # the picks are in particle order
    return idx, counts / n_robot, first


@nb.njit(cache=True, nogil=True)
def _systematic_rows(wn, n_robot):  # pragma: no cover - compiled
    """The systematic picks of :func:`select_robots` on normalised weights ``wn``, merged: indices, counts, first picks.

    As ``systematic_select(wn, n_robot, normalise=True)``: sequential cumulative sum (as
    ``np.cumsum``), divided by its last value, picks at ``(i + 1/2) / n_robot`` by a
    right-sided search, clipped to the last particle.
    """
    m = wn.size
    cum = np.empty(m)
    acc = 0.0
    for j in range(m):
        acc += wn[j]
        cum[j] = acc
    total = cum[m - 1]
    for j in range(m):
        cum[j] /= total
    idx = np.empty(n_robot, dtype=np.int64)
    counts = np.zeros(n_robot, dtype=np.int64)
    first = np.empty(n_robot, dtype=np.int64)
    n_sel = 0
    for i in range(n_robot):
        pick = min(np.searchsorted(cum, (i + 0.5) / n_robot, side="right"), m - 1)
        if n_sel == 0 or idx[n_sel - 1] != pick:  # picks are non-decreasing
            idx[n_sel] = pick
            first[n_sel] = i
            n_sel += 1
        counts[n_sel - 1] += 1
    return idx[:n_sel], counts[:n_sel], first[:n_sel]


def select_robots_numba(w: np.ndarray, n_robot: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`select_robots` with the systematic selection compiled: the same arrays (compared in the tests)."""
    w = w / w.sum()
    positive = np.flatnonzero(w > 0)
    if positive.size <= n_robot:
        return positive, w[positive], np.arange(positive.size)
    idx, counts, first = _systematic_rows(w, n_robot)
    return idx, counts / n_robot, first


_MORTON_CELLS = 1 << 10
# bit spreading table: _SPREAD[v] has the 10 bits of v at the even positions
_SPREAD = np.zeros(_MORTON_CELLS, dtype=np.int64)
for _bit in range(10):
    _SPREAD |= ((np.arange(_MORTON_CELLS) >> _bit) & 1) << (2 * _bit)
del _bit


_HASH_X, _HASH_Y = 0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F  # multiplicative hashes of the position bits
_KEY_LAST = np.iinfo(np.int64).max  # the sort key of zero-weight particles


def _morton(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Z-order index of the integer cells ``(x, y)``, ``0 <= x, y < 2^10``."""
    return _SPREAD[x] | (_SPREAD[y] << 1)


def merge_sources(s: np.ndarray, ws: np.ndarray, merge: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: merged components ``(B, U, 2)``, weights ``(B, U)`` (0 = padding), counts ``(B,)``.

    Exact duplicate source particles are merged (weights summed) and zero-weight ones
    dropped. The components are ordered along a Z-order (Morton) curve over a
    ``2^10 x 2^10`` grid on each row's bounding box, so that the systematic selection of
    outer components (:func:`outer_points`) is stratified in 2-D; the order depends on the
    source particles only. (Merging only saves work: the identity behind the Monte Carlo
    scheme holds for any split of a component into several.)
    """
    b = ws.shape[0]
    ws = ws / ws.sum(axis=1, keepdims=True)
    valid = ws > 0
    lo = np.min(s, axis=1, keepdims=True)
    scale = _MORTON_CELLS / np.maximum(np.max(s, axis=1, keepdims=True) - lo, 1e-300)
    q = np.clip((s - lo) * scale, 0, _MORTON_CELLS - 1).astype(np.int64)
    # sort key: Morton code (20 bits), then 43 bits of a hash of the exact position so
    # that exact duplicates are adjacent; zero-weight particles last
    bits = np.ascontiguousarray(s).view(np.uint64)
    hsh = (bits[..., 0] * np.uint64(_HASH_X)) ^ (bits[..., 1] * np.uint64(_HASH_Y))
    key = (_morton(q[..., 0], q[..., 1]) << 43) | (hsh >> np.uint64(21)).astype(np.int64)
    key[~valid] = _KEY_LAST
    order = np.argsort(key, axis=1, kind="stable")
    rows = np.arange(b)[:, None]
    ss = s[rows, order]
    ww = ws[rows, order]
    vv = ww > 0
    new = vv.copy()
    if merge:
        new[:, 1:] &= (ss[:, 1:, 0] != ss[:, :-1, 0]) | (ss[:, 1:, 1] != ss[:, :-1, 1])
    gid = np.cumsum(new, axis=1) - 1  # group of each valid entry
    counts = new.sum(axis=1)
    u = int(counts.max())
    flat = (rows * u + gid)[vv]
    merged_w = np.bincount(flat, weights=ww[vv], minlength=b * u).reshape(b, u)
    first = np.zeros((b, u), dtype=np.intp)  # padding repeats the first component
    r_new, c_new = np.nonzero(new)
    first[r_new, gid[r_new, c_new]] = c_new
    return ss[rows, first], merged_w, counts


@nb.njit(cache=True, nogil=True)
def _bounds(p):  # pragma: no cover - compiled
    """``(min x, max x, min y, max y)`` of the points ``p (M, 2)``, NaN where a coordinate is NaN
    (as ``ndarray.min`` / ``max``): plain loops, not numba's ``min`` / ``max`` of a strided
    view (each of those another compilation on a first run, together 1-2 s)."""
    lo_x = lo_y = np.inf
    hi_x = hi_y = -np.inf
    for j in range(p.shape[0]):
        x, y = p[j, 0], p[j, 1]
        if lo_x == lo_x and not x >= lo_x:
            lo_x = x
        if hi_x == hi_x and not x <= hi_x:
            hi_x = x
        if lo_y == lo_y and not y >= lo_y:
            lo_y = y
        if hi_y == hi_y and not y <= hi_y:
            hi_y = y
    return lo_x, hi_x, lo_y, hi_y


@nb.njit(cache=True, nogil=True)
def _merge_rows(s, wn, merge, spread):  # pragma: no cover - compiled
    """:func:`merge_sources` after the weight normalisation, one row at a time (same keys, same order, same sums)."""
    b, m = wn.shape
    comp = np.empty((b, m, 2))
    cw = np.zeros((b, m))
    counts = np.zeros(b, dtype=np.int64)
    bits = s.view(np.uint64)
    key = np.empty(m, dtype=np.int64)
    for r in range(b):
        lo_x, hi_x, lo_y, hi_y = _bounds(s[r])
        sc_x = _MORTON_CELLS / max(hi_x - lo_x, 1e-300)
        sc_y = _MORTON_CELLS / max(hi_y - lo_y, 1e-300)
        for j in range(m):
            if not wn[r, j] > 0:
                key[j] = _KEY_LAST
                continue
            qx = np.int64(min(max((s[r, j, 0] - lo_x) * sc_x, 0.0), _MORTON_CELLS - 1.0))
            qy = np.int64(min(max((s[r, j, 1] - lo_y) * sc_y, 0.0), _MORTON_CELLS - 1.0))
            h = (bits[r, j, 0] * np.uint64(_HASH_X)) ^ (bits[r, j, 1] * np.uint64(_HASH_Y))
            key[j] = ((spread[qx] | (spread[qy] << 1)) << 43) | np.int64(h >> np.uint64(21))
        order = np.argsort(key, kind="mergesort")  # stable (as kind="stable"); faster than a radix sort on a row
        g = -1
        for i in range(m):
            j = order[i]
            if not wn[r, j] > 0:
                break  # zero weights sort last
            if g < 0 or not merge or s[r, j, 0] != comp[r, g, 0] or s[r, j, 1] != comp[r, g, 1]:
                g += 1
                comp[r, g, 0] = s[r, j, 0]
                comp[r, g, 1] = s[r, j, 1]
            cw[r, g] += wn[r, j]
        counts[r] = g + 1
        for gg in range(g + 1, m):  # padding repeats the first component
            comp[r, gg, 0] = comp[r, 0, 0]
            comp[r, gg, 1] = comp[r, 0, 1]
    u = 0
    for r in range(b):
        u = max(u, counts[r])
    comp_u, cw_u = np.empty((b, u, 2)), np.empty((b, u))  # comp[:, :u], cw[:, :u], C-contiguous
    for r in range(b):
        for j in range(u):
            comp_u[r, j, 0] = comp[r, j, 0]
            comp_u[r, j, 1] = comp[r, j, 1]
            cw_u[r, j] = cw[r, j]
    return comp_u, cw_u, counts


def merge_sources_numba(s: np.ndarray, ws: np.ndarray, merge: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`merge_sources` by a numba loop: the same arrays, bit for bit (compared in the tests)."""
    return _merge_rows(np.ascontiguousarray(s, dtype=np.float64), ws / ws.sum(axis=1, keepdims=True), merge, _SPREAD)


def outer_points(
    cw: np.ndarray, counts: np.ndarray, slots: np.ndarray, n_outer: int, n_draws: int, k: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The outer sample design of each row: component index, weight and ``eps`` of every point.

    Returns ``pidx (B, P)``, ``pw (B, P)`` (each row sums to 1; 0 = padding) and
    ``eps (B, P, K)`` with ``P <= n_outer * n_draws``. A row with more than ``n_outer``
    merged components gets ``n_outer`` systematic picks with ``n_draws`` points each; a
    row with ``c <= n_outer`` components gets every component with its exact weight
    and ``n_draws * (n_outer // c)`` points each (the unused budget goes to more draws).
    """
    b = cw.shape[0]
    many = counts > n_outer
    p = n_outer * n_draws if np.any(many) else int(np.max(counts * (n_draws * (n_outer // counts))))
    tables = np.stack([common_draws(n_outer, n_draws, k, seed, int(slot)) for slot in slots])  # (B, O, D, K)
    pidx = np.zeros((b, p), dtype=np.intp)
    pw = np.zeros((b, p))
    eps = np.zeros((b, p, k))
    if np.any(many):
        picks = systematic_picks(cw[many], n_outer, normalise=True)  # (b', O)
        pidx[many] = np.repeat(picks, n_draws, axis=1)
        pw[many] = 1.0 / p
        eps[many] = tables[many].reshape(-1, p, k)
    few = np.flatnonzero(~many)
    if few.size:
        # a row of c <= n_outer components: m = n_outer // c picks of each, n_draws points
        # each; point i is of component j = i // (m n_draws), and component j takes the
        # table's slots j, j + c, j + 2c, ...
        c = counts[few, None]
        per = (n_outer // c) * n_draws
        i = np.arange(p)[None, :]
        used = i < c * per
        j = np.where(used, i // per, 0)
        slot = np.where(used, (i % per) // n_draws * c + j, 0)
        pidx[few] = j
        pw[few] = np.where(used, np.take_along_axis(cw[few], j, axis=1) / per, 0.0)
        eps[few] = np.where(used[..., None], tables[few[:, None], slot, i % n_draws], 0.0)
    return pidx, pw, eps


@nb.njit(cache=True, nogil=True)
def _outer_rows(cw, counts, tables, n_outer, n_draws, p):  # pragma: no cover - compiled
    """:func:`outer_points` one row at a time, with the rows' tables of draws ``(B, O, D, K)``: the same arrays."""
    b, u = cw.shape
    k = tables.shape[3]
    pidx = np.zeros((b, p), dtype=np.int64)
    pw = np.zeros((b, p))
    eps = np.zeros((b, p, k))
    cum = np.empty(u)
    for r in range(b):
        c = counts[r]
        if c > n_outer:
            acc = 0.0  # systematic picks with offset 1/2 on the normalised cumulative weights
            for j in range(u):
                acc += cw[r, j]
                cum[j] = acc
            for j in range(u):
                cum[j] /= acc
            for i in range(n_outer):
                pick = min(np.searchsorted(cum, (i + 0.5) / n_outer, side="right"), u - 1)
                for d in range(n_draws):
                    q = i * n_draws + d
                    pidx[r, q] = pick
                    pw[r, q] = 1.0 / p
                    for kk in range(k):  # element by element: a slice assignment per point is slow
                        eps[r, q, kk] = tables[r, i, d, kk]
        else:
            per = (n_outer // c) * n_draws
            for q in range(c * per):
                j = q // per
                pidx[r, q] = j
                pw[r, q] = cw[r, j] / per
                slot, d = (q % per) // n_draws * c + j, q % n_draws
                for kk in range(k):
                    eps[r, q, kk] = tables[r, slot, d, kk]
    return pidx, pw, eps


def outer_points_numba(
    cw: np.ndarray, counts: np.ndarray, slots: np.ndarray, n_outer: int, n_draws: int, k: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`outer_points` by a numba loop: the same arrays, bit for bit (compared in the tests)."""
    p = n_outer * n_draws if np.any(counts > n_outer) else int(np.max(counts * (n_draws * (n_outer // counts))))
    tables = draw_tables(n_outer, n_draws, k, seed, int(np.max(slots)) + 1)[slots]
    return _outer_rows(np.ascontiguousarray(cw), counts.astype(np.int64), tables, n_outer, n_draws, p)


class Design(NamedTuple):
    """The Monte Carlo sample design of eq. (10) for one belief, rows = selected robot particles.

    ``idx (B,)`` the selected robot particles and ``weight (B,)`` their weights in eq. (10);
    ``comp (B, U, 2)``, ``cw (B, U)`` (0 = padding) and ``counts (B,)`` the merged source
    components; ``pidx``, ``pw (B, P)`` and ``eps (B, P, K)`` the sample points
    (:func:`outer_points`), of which the first ``npts (B,)`` of each row are used (the rest
    is padding of weight 0). Integer arrays are int64, every array C-contiguous.
    """

    idx: np.ndarray
    weight: np.ndarray
    comp: np.ndarray
    cw: np.ndarray
    counts: np.ndarray
    pidx: np.ndarray
    pw: np.ndarray
    eps: np.ndarray
    npts: np.ndarray


def sample_design(
    w: np.ndarray,
    s: np.ndarray,
    ws: np.ndarray,
    k: int,
    n_robot: int,
    n_outer: int,
    n_draws: int,
    seed: int,
    merge: bool,
    *,
    log_weights: bool = False,
) -> Design:
    """:func:`select_robots`, :func:`merge_sources` and :func:`outer_points` for ``K = k`` robots.

    With ``log_weights``, ``ws`` are log source weights, exponentiated on the selected rows only.
    """
    idx, wt, slots = select_robots_numba(w, n_robot)
    comp, cw, counts = merge_sources_numba(s[idx], np.exp(ws[idx]) if log_weights else ws[idx], merge)
    pidx, pw, eps = outer_points_numba(cw, counts, slots, n_outer, n_draws, k, seed)
    npts = np.where(counts > n_outer, n_outer * n_draws, counts * (n_draws * (n_outer // counts)))
    arrays = (idx, wt, comp, cw, counts, pidx, pw, eps, npts)
    return Design(*(np.ascontiguousarray(a, dtype=np.int64 if a.dtype.kind in "iu" else np.float64) for a in arrays))
