"""The deterministic subsample on which the mutual-information Monte Carlo evaluates eq. (10).

:mod:`policies.mutual_information` does not evaluate every particle of the belief. This
module chooses, from the weights and the source particles only (never from the robot
positions, so the estimate stays a smooth function of them):

* the robot particles evaluated, by systematic selection with a fixed offset
  (:func:`select_robots`, with :func:`slass_env.belief.resampling.systematic_select`);
* per selected robot particle, the merged source components (exact duplicates summed,
  zero weights dropped), in Z-order (Morton) along the row's bounding box
  (:func:`merge_sources`);
* the components that carry sample points and the standard-normal draws of each point
  (:func:`outer_points`, the draws from :mod:`policies.mi_draws`).
"""

from __future__ import annotations

import numpy as np

from slass_env.belief.resampling import systematic_picks, systematic_select

from .mi_draws import common_draws

__all__ = ["merge_sources", "outer_points", "select_robots"]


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


_MORTON_CELLS = 1 << 10
# bit spreading table: _SPREAD[v] has the 10 bits of v at the even positions
_SPREAD = np.zeros(_MORTON_CELLS, dtype=np.int64)
for _bit in range(10):
    _SPREAD |= ((np.arange(_MORTON_CELLS) >> _bit) & 1) << (2 * _bit)
del _bit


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
    hsh = (bits[..., 0] * np.uint64(0x9E3779B97F4A7C15)) ^ (bits[..., 1] * np.uint64(0xC2B2AE3D27D4EB4F))
    key = (_morton(q[..., 0], q[..., 1]) << 43) | (hsh >> np.uint64(21)).astype(np.int64)
    key[~valid] = np.iinfo(np.int64).max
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
    pidx = np.zeros((b, p), dtype=np.intp)
    pw = np.zeros((b, p))
    eps = np.zeros((b, p, k))
    if np.any(many):
        picks = systematic_picks(cw[many], n_outer, normalise=True)  # (b', O)
        pidx[many] = np.repeat(picks, n_draws, axis=1)
        pw[many] = 1.0 / p
    for row in range(b):
        c = int(counts[row])
        table = common_draws(n_outer, n_draws, k, seed, int(slots[row]))  # (n_outer, n_draws, K)
        if c > n_outer:
            eps[row] = table.reshape(-1, k)
        else:
            # component j takes the table's slots j, j + c, j + 2c, ...
            m = n_outer // c
            per = m * n_draws
            q = c * per
            pidx[row, :q] = np.repeat(np.arange(c), per)
            pw[row, :q] = np.repeat(cw[row, :c] / per, per)
            eps[row, :q] = table[: m * c].reshape(m, c, n_draws, k).transpose(1, 0, 2, 3).reshape(q, k)
    return pidx, pw, eps
