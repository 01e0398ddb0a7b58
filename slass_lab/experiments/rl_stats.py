"""Statistics for learned agents over training seeds, in the manner of rliable (Agarwal et
al., "Deep RL at the edge of the statistical precipice", NeurIPS 2021): the interquartile
mean (IQM) and 95 % stratified-bootstrap confidence intervals.

A learned agent's result varies with its training seed *and* with the evaluation trial, so
the bootstrap is two-level: every replicate draws the training seeds with replacement, then,
within each drawn seed, its trials with replacement, and computes the statistic over the
pooled draw. A scripted policy (one "seed") reduces to the ordinary bootstrap over trials.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy.stats import trim_mean

__all__ = ["iqm", "mean", "seed_trial_bootstrap"]

Statistic = Callable[[np.ndarray], float]


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x, 0.25)``)."""
    x = np.asarray(x, dtype=float)
    return float(trim_mean(x, 0.25)) if x.size else float("nan")


def mean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(x.mean()) if x.size else float("nan")


def seed_trial_bootstrap(
    values_by_seed: Sequence[np.ndarray],
    statistic: Statistic = iqm,
    replicates: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(point, low, high)`` of ``statistic`` over the pooled values, with the two-level
    percentile bootstrap CI described in the module docstring.

    Args:
        values_by_seed: one array of per-trial values per training seed (a seed's array
            may be empty, e.g. cycles to finish of a seed that never finished).
        statistic: of a 1-D array (:func:`iqm`, :func:`mean`, ...).

    Raises:
        ValueError: no seed, or ``replicates < 1``, or ``confidence`` outside (0, 1).
    """
    groups = [np.asarray(v, dtype=float).ravel() for v in values_by_seed]
    if not groups:
        raise ValueError("values_by_seed: at least one seed is needed")
    if int(replicates) < 1:
        raise ValueError(f"replicates must be >= 1, got {replicates!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    pooled = np.concatenate(groups)
    point = statistic(pooled)
    if pooled.size == 0:
        return point, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    stats = np.empty(int(replicates))
    n = len(groups)
    for b in range(stats.size):
        draw = [groups[i] for i in rng.integers(0, n, n)]
        draw = [g[rng.integers(0, g.size, g.size)] for g in draw if g.size]
        stats[b] = statistic(np.concatenate(draw)) if draw else np.nan
    tail = 100 * (1 - confidence) / 2
    low, high = np.nanpercentile(stats, [tail, 100 - tail])
    return point, float(low), float(high)
