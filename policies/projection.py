"""The collision constraint of eq. (12): ||x_{N+1,k1} - x_{N+1,k2}|| >= d_min for every pair.

Projection of a set of desired controls of norm ``step_length`` onto the feasible set,
shared by every policy that projects (:func:`feasible_directions` scales desired
directions first). The constraint is evaluated on the robots' estimated positions (the
central robot does not know the true ones) plus the controls.
"""

from __future__ import annotations

from functools import lru_cache
from typing import cast

import numba as nb
import numpy as np

#: Candidate headings searched by the projection (every 2.5 degrees).
NUM_HEADINGS = 144


def separation_ok(positions: np.ndarray, d_min: float | np.ndarray) -> bool:
    """True when every pair of rows of ``positions (K, 2)`` is at least ``d_min`` apart
    (a number, or a (K, K) matrix of required distances)."""
    k = positions.shape[0]
    if k < 2:
        return True
    i, j = np.triu_indices(k, 1)
    need = cast(np.ndarray, d_min)[i, j] if np.ndim(d_min) else d_min
    return bool(np.all(np.hypot(*(positions[i] - positions[j]).T) >= need))


def project_controls(
    positions: np.ndarray,
    controls: np.ndarray,
    moving: np.ndarray,
    d_min: float,
    step_length: float,
    margin: float = 0.0,
    sweeps: int = 3,
    backend: str = "numba",
) -> tuple[np.ndarray, bool]:
    """Nearest feasible controls to ``controls (K, 2)`` (norm ``step_length`` or 0).

    Planned positions are ``positions + controls``. Two moving robots must plan at least
    ``d_min + margin`` apart (the margin absorbs localisation and control errors); a pair
    with a stopped robot, which stands still, needs ``d_min``: a stopped robot near the
    source must not lock the others out of the stop radius.

    Robots are visited in turn (a few Gauss-Seidel sweeps); a robot whose planned position
    is too close to another's keeps its heading if it can, otherwise it takes the
    feasible heading (on a grid of :data:`NUM_HEADINGS`) closest in angle to the desired
    one, given the others' planned positions. Robots with ``moving[k] = False`` stay put.
    If the margin cannot be kept, the projection is redone with d_min alone. When no
    heading of a robot is feasible even then (robots already closer than d_min - 2 step),
    it takes the heading that maximises its smallest planned distance to the others.

    Returns ``(controls, feasible)``, feasible meaning every planned pair >= d_min (eq. 12).

    ``backend="numba"`` (default) runs the sweeps and the checks in compiled loops
    (:func:`_project_fast`, a few microseconds instead of 0.1-0.2 ms at K = 3, called
    several times per MI decision); ``"numpy"`` is the readable reference
    (:func:`_project`). Both return the same bits (compared in the tests).
    """
    k = positions.shape[0]
    c = np.where(moving[:, None], controls, 0.0).astype(float)
    if k < 2:
        return c, True
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
    fast = backend == "numba"
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    if fast and _feasible_as_is(positions, c, moving, float(d_min), float(margin) if margin > 0 else 0.0):
        return c, True  # the usual case: the first projection would keep every control
    both_moving = moving[:, None] & moving[None, :]
    for extra in (margin, 0.0) if margin > 0 else (0.0,):
        need = np.where(both_moving, d_min + extra, d_min)
        if fast:
            out = _project_fast(positions, c, moving, need, step_length, sweeps)
            if _separation_ok_nb(positions + out, need):
                return out, True
            continue
        out = _project(positions, c, moving, need, step_length, sweeps)
        if separation_ok(positions + out, need):
            return out, True
    if fast:
        return out, bool(_separation_ok_nb(positions + out, np.full((k, k), float(d_min))))
    return out, separation_ok(positions + out, d_min)


def feasible_directions(
    positions: np.ndarray,
    directions: np.ndarray,
    moving: np.ndarray,
    d_min: float,
    step_length: float,
    margin: float = 0.0,
    *,
    as_controls: bool = False,
) -> tuple[np.ndarray, bool]:
    """Desired ``directions (K, 2)`` (any length) as feasible actions: normalise, project (eq. 12), scale.

    Each direction is scaled to a control of norm ``step_length`` (a zero direction stays
    zero), the controls are projected with :func:`project_controls` (``moving`` and
    ``margin`` as there) and divided by ``step_length``, giving the env's actions (unit or
    zero rows). With ``as_controls=True`` the projected controls themselves are returned
    (metres, not divided), for an optimiser that iterates on them
    (:class:`policies.mi.MIGradientPolicy`).

    Returns ``(actions or controls, feasible)``, feasible meaning every planned pair >= d_min.
    """
    norm = np.linalg.norm(directions, axis=1, keepdims=True)
    controls = step_length * directions / np.where(norm > 0, norm, 1.0)
    controls, feasible = project_controls(positions, controls, moving, d_min, step_length, margin=margin)
    return (controls if as_controls else controls / step_length), feasible


@nb.njit(cache=True, nogil=True)
def feasible_directions_as_is(
    positions: np.ndarray,
    directions: np.ndarray,
    moving: np.ndarray,
    d_min: float,
    step_length: float,
    margin: float,
    out: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """:func:`feasible_directions`'s usual case, compiled (for a caller in numba code, or with
    float64 (K, 2) ``positions``, ``directions``, ``out`` and a bool (K,) ``moving``).

    Writes into ``out`` the actions :func:`feasible_directions` returns when
    :func:`project_controls` keeps every control as it is (its :func:`_feasible_as_is`
    check: every planned pair at least ``d_min + margin`` apart, ``d_min`` with a robot that
    does not move), and returns True; returns False when the controls need the projection
    (``out`` then holds them unprojected: call :func:`feasible_directions`). The same
    operations in the same order as the numpy path, so the same bits (tested):
    ``step * d / ||d||`` (``||d||`` as ``np.linalg.norm``'s, 1 for a zero row), zero for a
    robot that does not move, divided by ``step``.
    """
    k = directions.shape[0]
    c = np.zeros((k, 2))
    for r in range(k):
        if moving[r]:
            dx, dy = directions[r, 0], directions[r, 1]
            norm = np.sqrt(dx * dx + dy * dy)
            norm = norm if norm > 0 else 1.0
            c[r, 0] = step_length * dx / norm
            c[r, 1] = step_length * dy / norm
    for r in range(k):
        out[r, 0] = c[r, 0] / step_length
        out[r, 1] = c[r, 1] / step_length
    if k < 2:
        return True
    return _feasible_as_is(positions, c, moving, d_min, margin if margin > 0 else 0.0)


def _project(positions, c, moving, need, step_length, sweeps):
    k = positions.shape[0]
    c = c.copy()
    if separation_ok(positions + c, need):
        return c
    angles = 2 * np.pi * np.arange(NUM_HEADINGS) / NUM_HEADINGS
    ring = step_length * np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (H, 2)
    desired = np.arctan2(c[:, 1], c[:, 0])
    for _ in range(sweeps):
        for r in np.flatnonzero(moving):
            others = np.delete(np.arange(k), r)
            planned = positions[others] + c[others]  # (K-1, 2)
            req = need[r, others]
            if np.all(np.hypot(*(positions[r] + c[r] - planned).T) >= req):
                continue
            cand = positions[r] + ring  # (H, 2)
            dist = np.hypot(cand[:, None, 0] - planned[None, :, 0], cand[:, None, 1] - planned[None, :, 1])  # (H, K-1)
            ok = np.all(dist >= req[None, :], axis=1)
            if ok.any():
                gap = np.abs(np.angle(np.exp(1j * (angles - desired[r]))))
                h = int(np.argmin(np.where(ok, gap, np.inf)))
            else:
                h = int(np.argmax((dist - req[None, :]).min(axis=1)))
            c[r] = ring[h]
        if separation_ok(positions + c, need):
            break
    return c


@lru_cache(maxsize=16)
def _ring(step_length: float) -> tuple[np.ndarray, np.ndarray]:
    """The candidate headings of :func:`_project` and their controls (H, 2), as it computes them (read-only)."""
    angles = 2 * np.pi * np.arange(NUM_HEADINGS) / NUM_HEADINGS
    ring = step_length * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    angles.flags.writeable = ring.flags.writeable = False
    return angles, ring


def _project_fast(positions, c, moving, need, step_length, sweeps):
    """:func:`_project` with the sweeps in :func:`_sweeps_nb` (the angular gaps numpy's, so the same bits)."""
    c = c.copy()
    if _separation_ok_nb(positions + c, need):
        return c
    angles, ring = _ring(float(step_length))
    desired = np.arctan2(c[:, 1], c[:, 0])
    gap = np.abs(np.angle(np.exp(1j * (angles[None, :] - desired[:, None]))))  # (K, H)
    _sweeps_nb(positions, c, np.flatnonzero(moving), np.ascontiguousarray(need, dtype=np.float64), ring, gap, sweeps)
    return c


@nb.njit(cache=True, nogil=True)
def _feasible_as_is(positions, c, moving, d_min, margin):  # pragma: no cover - compiled
    """``separation_ok(positions + c, need)`` for the first ``need`` of :func:`project_controls`
    (``d_min + margin`` between two moving robots, ``d_min`` otherwise), without forming it."""
    k = positions.shape[0]
    for i in range(k):
        for j in range(i + 1, k):
            need = d_min + margin if moving[i] and moving[j] else d_min
            dx = (positions[i, 0] + c[i, 0]) - (positions[j, 0] + c[j, 0])
            dy = (positions[i, 1] + c[i, 1]) - (positions[j, 1] + c[j, 1])
            if not np.hypot(dx, dy) >= need:
                return False
    return True


@nb.njit(cache=True, nogil=True)
def _separation_ok_nb(p, need):  # pragma: no cover - compiled
    """:func:`separation_ok` with a (K, K) ``need``."""
    k = p.shape[0]
    for i in range(k):
        for j in range(i + 1, k):
            if not np.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]) >= need[i, j]:
                return False
    return True


@nb.njit(cache=True, nogil=True)
def _sweeps_nb(positions, c, movers, need, ring, gap, sweeps):  # pragma: no cover - compiled
    """The Gauss-Seidel sweeps of :func:`_project` on ``c`` in place (first minimum / maximum, as argmin / argmax)."""
    k = positions.shape[0]
    h_n = ring.shape[0]
    planned = np.empty((k, 2))
    for _ in range(sweeps):
        for r in movers:
            for o in range(k):
                planned[o, 0] = positions[o, 0] + c[o, 0]
                planned[o, 1] = positions[o, 1] + c[o, 1]
            fine = True
            for o in range(k):
                if o != r and not np.hypot(planned[r, 0] - planned[o, 0], planned[r, 1] - planned[o, 1]) >= need[r, o]:
                    fine = False
            if fine:
                continue
            best_ok, best_gap = -1, np.inf
            best_any, best_margin = -1, -np.inf
            for h in range(h_n):
                cx = positions[r, 0] + ring[h, 0]
                cy = positions[r, 1] + ring[h, 1]
                ok = True
                worst = np.inf
                for o in range(k):
                    if o == r:
                        continue
                    d = np.hypot(cx - planned[o, 0], cy - planned[o, 1])
                    if not d >= need[r, o]:
                        ok = False
                    worst = min(worst, d - need[r, o])
                if ok and (best_ok < 0 or gap[r, h] < best_gap):
                    best_ok, best_gap = h, gap[r, h]
                if best_any < 0 or worst > best_margin:
                    best_any, best_margin = h, worst
            h = best_ok if best_ok >= 0 else best_any
            c[r, 0] = ring[h, 0]
            c[r, 1] = ring[h, 1]
        if _separation_ok_nb(positions + c, need):
            break


def project_one(
    positions: np.ndarray, controls: np.ndarray, robot: int, need: np.ndarray, step_length: float
) -> tuple[np.ndarray, bool]:
    """Project robot ``robot``'s control alone, the others' ``controls`` fixed (eq. 12).

    The decentralised controller's projection (:mod:`policies.mi.decentralised`): the row
    ``robot`` of ``controls (K, 2)`` is scaled to ``step_length`` and, if its planned
    position is closer to another's than ``need[j]`` (``(K,)`` metres), replaced by the
    feasible heading of :func:`project_controls`'s grid closest in angle (the one that
    maximises the smallest margin if none is). Returns ``(controls, feasible)``, feasible
    meaning robot ``robot``'s planned position keeps ``need`` from every other's.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    c = np.array(controls, dtype=np.float64)
    norm = float(np.hypot(c[robot, 0], c[robot, 1]))
    c[robot] = c[robot] * (step_length / norm) if norm > 0 else (step_length, 0.0)
    k = positions.shape[0]
    if k < 2:
        return c, True
    need = np.asarray(need, dtype=np.float64)
    mat = np.zeros((k, k))
    mat[robot, :] = need
    mat[:, robot] = need
    planned = positions + c

    def ok(p):
        d = np.hypot(*(p[robot] - np.delete(p, robot, axis=0)).T)
        return bool(np.all(d >= np.delete(need, robot)))

    if ok(planned):
        return c, True
    angles, ring = _ring(float(step_length))
    desired = np.arctan2(c[:, 1], c[:, 0])
    gap = np.abs(np.angle(np.exp(1j * (angles[None, :] - desired[:, None]))))
    _sweeps_nb(positions, c, np.array([robot], dtype=np.intp), mat, ring, gap, 1)
    return c, ok(positions + c)
