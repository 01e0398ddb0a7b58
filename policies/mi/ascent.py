"""Quasi-Newton ascent of the predicted mutual information (eq. 10-11) over the robots' headings.

The controls of :class:`policies.mi.MIGradientPolicy` are ``c_k = step (cos theta_k,
sin theta_k)`` for the moving robots, so eq. (10) is a smooth function ``I(theta)`` of K
headings at most (the Monte Carlo estimate uses common random numbers,
:mod:`policies.mi.objective`). Near its maximum it is close to quadratic and flat
(at the paper's configurations a heading 30 degrees off the best costs about 1e-4 nats),
so plain gradient steps of bounded length converge slowly. This module takes BFGS
steps in heading space,

    s = B^-1 G,     G_k = dI/dtheta_k = g_k . dc_k/dtheta_k = g_k . (-c_k,y, c_k,x),

with ``B`` the BFGS estimate of ``-d2I/dtheta2``, each step capped at ``trust`` radians
per robot, mapped to controls and projected onto the d_min constraint of eq. (12) by the
caller's ``project``. A step that does not increase ``I`` is rejected and the cap halved.
The ascent stops when the Newton step, or the step left after the projection, is below
``angle_tolerance`` radians per robot.
``B`` is returned to be the warm start of the next decision, whose objective has nearly
the same curvature: a decision then usually takes one step. A ``B`` that no step of the
decision updated is returned times 0.8, so that a stale, too stiff curvature (Newton steps
below the tolerance) cannot freeze the headings.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np

__all__ = ["heading_gradient", "quasi_newton_ascent"]

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]
Projection = Callable[[np.ndarray], tuple[np.ndarray, bool]]


def heading_gradient(g: np.ndarray, c: np.ndarray) -> np.ndarray:
    """dI/dtheta_k = g_k . dc_k/dtheta_k (K,) from dI/dc ``g`` (K, 2) at the controls ``c`` (K, 2)."""
    return c[:, 0] * g[:, 1] - c[:, 1] * g[:, 0]


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Heading change (rad, in (-pi, pi]) from the controls ``a`` to ``b`` (n, 2)."""
    return np.angle(np.exp(1j * (np.arctan2(b[:, 1], b[:, 0]) - np.arctan2(a[:, 1], a[:, 0]))))


def _usable(b: np.ndarray | None, n: int) -> bool:
    if b is None or b.shape != (n, n) or not np.all(np.isfinite(b)):
        return False
    if n == 1:
        return bool(b[0, 0] > 0)  # what the Cholesky factorisation of a 1 x 1 matrix checks
    try:
        np.linalg.cholesky(b)
    except np.linalg.LinAlgError:
        return False
    return True


def quasi_newton_ascent(
    objective: Objective,
    project: Projection,
    start: tuple[np.ndarray, float, np.ndarray, bool],
    moving: np.ndarray,
    step_length: float,
    *,
    iterations: int,
    trust: float,
    angle_tolerance: float,
    curvature: np.ndarray | None = None,
) -> tuple[tuple[np.ndarray, float, bool], np.ndarray | None]:
    """BFGS ascent of ``objective`` over the headings of the ``moving`` robots (see the module docstring).

    Args:
        objective: ``c (K, 2) -> (I, dI/dc (K, 2))``.
        project: ``c -> (feasible controls, feasible)`` (eq. 12).
        start: ``(c, I, dI/dc, feasible)`` at the starting controls (norm ``step_length``
            for the moving robots, 0 for the others).
        iterations: at most this many evaluations of ``objective``.
        trust: largest heading change of a step per robot (rad); halved on a rejection.
        angle_tolerance: stop when the Newton step is below this per robot (rad).
        curvature: the previous decision's ``B`` (warm start), or None; if it is not a
            positive definite (n, n) matrix, ``B = (max |G| / trust) I``, so that the
            first step has length ``trust``.

    Returns:
        ``((c, I, feasible) of the best controls evaluated, B)``.
    """
    idx = np.flatnonzero(moving)
    cur_c, cur_val, cur_g, feasible = start
    best = (cur_c, cur_val, feasible)
    grad = heading_gradient(cur_g, cur_c)[idx]
    if not np.all(np.isfinite(grad)) or not np.any(grad):
        return best, curvature
    b = (
        cast(np.ndarray, curvature)
        if _usable(curvature, idx.size)
        else np.eye(idx.size) * (np.max(np.abs(grad)) / trust)
    )
    updated = False
    for _ in range(iterations):
        s = grad / b[0, 0] if idx.size == 1 else np.linalg.solve(b, grad)  # the same bits for n = 1
        size = np.max(np.abs(s))
        if not np.isfinite(size) or size < angle_tolerance:
            break
        if size > trust:
            s *= trust / size
        theta = np.arctan2(cur_c[idx, 1], cur_c[idx, 0]) + s
        want = np.zeros_like(cur_c)
        want[idx] = step_length * np.stack([np.cos(theta), np.sin(theta)], axis=1)
        cand, cand_feasible = project(want)
        taken = _turn(cur_c[idx], cand[idx])  # the step left after the projection (which may hold a robot back)
        if np.max(np.abs(taken)) < angle_tolerance:
            break  # the constraint leaves no room in the Newton direction
        val, g = objective(cand)
        if not val > cur_val:
            trust = 0.5 * min(size, trust)
            continue
        new_grad = heading_gradient(g, cand)[idx]
        if not np.all(np.isfinite(new_grad)):
            break
        # BFGS update of B ~ -d2I/dtheta2
        y = grad - new_grad
        sy = float(taken @ y)
        if sy > 1e-12 * np.linalg.norm(taken) * np.linalg.norm(y):
            bs = b @ taken
            b = b - np.outer(bs, bs) / float(taken @ bs) + np.outer(y, y) / sy
            updated = True
        cur_c, cur_val, grad = cand, val, new_grad
        if val > best[1]:
            best = (cand, val, cand_feasible)
    # a curvature that no step has checked is relaxed for the next decision: a stale, too
    # large B (Newton steps below the tolerance) would otherwise never be corrected
    return best, (b if updated else 0.8 * b)
