"""Robot pairs and distances: the geometry every other module of the model shares."""

from __future__ import annotations

import numpy as np


def pair_indices(num_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Robot pairs ``(k1, k2)``, ``k1 < k2``, in the paper's order (0,1), (0,2), ..., (1,2), ...

    This is the order of the inter-robot ranges in z_n (eq. 2) everywhere in the package.
    """
    k1, k2 = np.triu_indices(num_robots, k=1)
    return k1.astype(np.intp), k2.astype(np.intp)


def num_pairs(num_robots: int) -> int:
    """K(K-1)/2, the number of inter-robot ranges per cycle."""
    return num_robots * (num_robots - 1) // 2


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``||a - b||`` over the last axis (size 2), broadcasting the rest.

    Works coordinate by coordinate, so the broadcast temporaries are contiguous.
    """
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def farthest_corner_distance(points: np.ndarray, area: tuple[float, float, float, float]) -> np.ndarray:
    """Largest distance from each point (..., 2) to a corner of ``area`` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = area
    dx = np.maximum(np.abs(points[..., 0] - x0), np.abs(points[..., 0] - x1))
    dy = np.maximum(np.abs(points[..., 1] - y0), np.abs(points[..., 1] - y1))
    return np.hypot(dx, dy)
