"""The collision constraint of eq. (12): ||x_{N+1,k1} - x_{N+1,k2}|| >= d_min for every pair.

Projection of a set of desired unit-norm controls onto the feasible set, shared by every
scripted policy. The constraint is evaluated on the robots' estimated positions (the
central robot does not know the true ones) plus the controls.
"""

from __future__ import annotations

import numpy as np

#: Candidate headings searched by the projection (every 2.5 degrees).
NUM_HEADINGS = 144


def separation_ok(positions: np.ndarray, d_min: float) -> bool:
    """True when every pair of rows of ``positions (K, 2)`` is at least ``d_min`` apart."""
    k = positions.shape[0]
    if k < 2:
        return True
    i, j = np.triu_indices(k, 1)
    return bool(np.all(np.hypot(*(positions[i] - positions[j]).T) >= d_min))


def project_controls(
    positions: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    d_min: float,
    step_length: float,
    sweeps: int = 3,
) -> tuple[np.ndarray, bool]:
    """Nearest feasible controls to ``controls (K, 2)`` (norm ``step_length`` or 0).

    Robots are visited in turn (a few Gauss-Seidel sweeps); a robot whose planned position
    is too close to another's keeps its heading if it can, otherwise it takes the
    feasible heading (on a grid of :data:`NUM_HEADINGS`) closest in angle to the desired
    one, given the others' planned positions. Robots with ``moving[k] = False`` stay put.
    When no heading of a robot is feasible (robots already closer than d_min - 2 step),
    it takes the heading that maximises its smallest planned distance to the others:
    the constraint is then violated for this cycle, and the function says so.

    Returns ``(controls, feasible)``.
    """
    k = positions.shape[0]
    c = np.where(moving[:, None], controls, 0.0).astype(float)
    if k < 2 or separation_ok(positions + c, d_min):
        return c, True
    angles = 2 * np.pi * np.arange(NUM_HEADINGS) / NUM_HEADINGS
    ring = step_length * np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (H, 2)
    desired = np.arctan2(c[:, 1], c[:, 0])
    for _ in range(sweeps):
        for r in np.flatnonzero(moving):
            others = np.delete(np.arange(k), r)
            planned = positions[others] + c[others]  # (K-1, 2)
            if np.all(np.hypot(*(positions[r] + c[r] - planned).T) >= d_min):
                continue
            cand = positions[r] + ring  # (H, 2)
            dist = np.hypot(cand[:, None, 0] - planned[None, :, 0], cand[:, None, 1] - planned[None, :, 1]).min(axis=1)
            ok = dist >= d_min
            if ok.any():
                gap = np.abs(np.angle(np.exp(1j * (angles - desired[r]))))
                h = int(np.argmin(np.where(ok, gap, np.inf)))
            else:
                h = int(np.argmax(dist))
            c[r] = ring[h]
        if separation_ok(positions + c, d_min):
            return c, True
    return c, separation_ok(positions + c, d_min)
