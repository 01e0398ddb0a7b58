"""Systematic resampling (Arulampalam et al. 2002, Alg. 2), for one weight vector or many rows at once."""

from __future__ import annotations

import numpy as np


def effective_sample_size(weights: np.ndarray) -> np.ndarray:
    """1 / sum w^2 over the last axis, for normalised weights."""
    return 1.0 / np.sum(weights * weights, axis=-1)


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices of a systematic resample of the normalised 1-D ``weights`` (one uniform draw)."""
    m = weights.shape[0]
    cum = np.cumsum(weights)
    cum[-1] = 1.0  # guard against round-off leaving the last bin short
    positions = (rng.random() + np.arange(m)) / m
    return np.minimum(np.searchsorted(cum, positions, side="right"), m - 1)


def systematic_resample_rows(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Row-wise systematic resampling of normalised weights ``(R, M)``: indices ``(R, M)``.

    One uniform draw u_r per row. With the row's cumulative weights C_j, particle j is
    copied ``floor(M C_j - u_r) - floor(M C_{j-1} - u_r)`` times, which is exactly what
    the pointer sweep of systematic resampling gives; the copies of all rows are then laid
    out with one ``np.repeat`` (no per-row loop, no search).
    """
    r, m = weights.shape
    cum = np.cumsum(weights, axis=1)
    cum[:, -1] = 1.0  # each row then yields exactly m copies
    u = rng.random((r, 1))
    edges = np.floor(cum * m - u)
    counts = np.diff(edges, axis=1, prepend=np.floor(-u)).astype(np.intp).ravel()
    flat = np.repeat(np.arange(r * m), counts)
    return flat.reshape(r, m) - (np.arange(r) * m)[:, None]


def systematic_picks(weights: np.ndarray, n: int, offset: float = 0.5, *, normalise: bool = False) -> np.ndarray:
    """Deterministic systematic selection: the indices ``(..., n)`` of ``n`` picks on the last axis of ``weights``.

    Pick ``i`` is the first particle whose cumulative weight exceeds ``(i + offset) / n``:
    the pointer sweep of :func:`systematic_resample` with a fixed ``offset`` in [0, 1)
    instead of a uniform draw. The picks are in particle order, and a particle of
    normalised weight ``w`` is picked ``n w`` times, rounded up or down. Leading axes of
    ``weights`` are independent rows.

    ``weights`` are normalised and the last cumulative weight is set to exactly 1 (as in
    :func:`systematic_resample`); with ``normalise=True`` they may be any non-negative
    weights with a positive sum per row, and the cumulative weights are divided by their
    total instead.
    """
    if not 0.0 <= offset < 1.0:
        raise ValueError(f"offset must be in [0, 1), got {offset!r}")
    cum = np.cumsum(weights, axis=-1, dtype=np.float64)
    if normalise:
        cum /= cum[..., -1:]
    else:
        cum[..., -1] = 1.0  # guard against round-off leaving the last bin short
    points = (np.arange(n) + offset) / n
    if cum.ndim == 1:
        idx = np.searchsorted(cum, points, side="right")
    else:
        rows = cum.reshape(-1, cum.shape[-1])
        idx = np.stack([np.searchsorted(c, points, side="right") for c in rows]).reshape(cum.shape[:-1] + (n,))
    return np.minimum(idx, weights.shape[-1] - 1)


def systematic_select(
    weights: np.ndarray, n: int, offset: float = 0.5, *, normalise: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`systematic_picks` of a 1-D ``weights``, merged: the distinct picked indices
    (ascending) and how many of the ``n`` picks each got (summing to ``n``)."""
    return np.unique(systematic_picks(weights, n, offset, normalise=normalise), return_counts=True)
