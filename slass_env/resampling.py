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

    One uniform draw per row; all rows are resampled in a single ``searchsorted`` by
    offsetting row r's cumulative weights and positions by r.
    """
    r, m = weights.shape
    cum = np.cumsum(weights, axis=1)
    cum[:, -1] = 1.0
    offsets = np.arange(r, dtype=float)[:, None]
    cum += offsets
    positions = (rng.random((r, 1)) + np.arange(m)[None, :]) / m + offsets
    idx = np.searchsorted(cum.ravel(), positions.ravel(), side="right").reshape(r, m)
    idx -= (np.arange(r) * m)[:, None]
    return np.clip(idx, 0, m - 1)
