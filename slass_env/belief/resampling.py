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
