"""The belief's probability that each robot is within the stop radius of the source
(``SLASSConfig(stop_rule="belief")``).

For the RBPF (eq. 6-9), with robot particles x^(i) (weights w^(i)) and, per robot
particle, source particles x0^(i,j) (weights w^(i,j), each set normalised), robot k's
stop probability is the posterior mass of the joint hypotheses that put it within r of
the source::

    P_k = sum_i w^(i) sum_j w^(i,j) [ ||x_k^(i) - x0^(i,j)|| <= r ]

The same sum serves any belief in the layout of
:meth:`~slass_env.belief.Belief.source_hypotheses`: R robot hypotheses, each carrying a
set of S source hypotheses (the two-stage belief: one hypothesis, the stage-1 estimate,
carrying its M_r M_s source particles, as its source filter takes the robots to be there).
It runs once per cycle, in numpy, one robot at a time (work arrays of N R S elements).
Every env's row is summed on its own, in a fixed order: the single env (N = 1) and the
batched env give the same numbers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def stop_probability_xy(
    robot_x: np.ndarray,
    robot_y: np.ndarray,
    robot_weights: np.ndarray,
    source_x: np.ndarray,
    source_y: np.ndarray,
    source_weights: np.ndarray,
    radius: float,
) -> np.ndarray:
    """P_k of every env and robot, ``(N, K)``, from coordinate arrays.

    ``robot_x, robot_y (N, R, K)``: x_k^(i); ``robot_weights (N, R)``: w^(i);
    ``source_x, source_y (N, R, S)``: x0^(i,j); ``source_weights (N, R, S)``: w^(i,j)
    (linear, each env's w^(i) and each set's w^(i,j) normalised); ``radius`` r (m).
    """
    n, _, k = robot_x.shape
    r2 = float(radius) ** 2
    out = np.empty((n, k))
    dx = np.empty(source_x.shape)
    dy = np.empty(source_x.shape)
    inside = np.empty(source_x.shape, dtype=bool)
    for kk in range(k):
        np.subtract(source_x, robot_x[:, :, kk, None], out=dx)
        np.subtract(source_y, robot_y[:, :, kk, None], out=dy)
        dx *= dx
        dy *= dy
        dx += dy  # squared distances ||x_k^(i) - x0^(i,j)||^2
        np.less_equal(dx, r2, out=inside)
        np.multiply(source_weights, inside, out=dy)  # w^(i,j) [...]
        out[:, kk] = np.sum(robot_weights * np.sum(dy, axis=-1), axis=-1)
    return out


def stop_probability(
    robot_particles: ArrayLike,
    robot_weights: ArrayLike,
    source_particles: ArrayLike,
    source_weights: ArrayLike,
    radius: float,
) -> np.ndarray:
    """P_k = sum_i w^(i) sum_j w^(i,j) [||x_k^(i) - x0^(i,j)|| <= radius] for every env, ``(N, K)``.

    The arguments are :meth:`~slass_env.belief.Belief.source_hypotheses` with a leading
    env axis: ``robot_particles (N, R, K, 2)``, ``robot_weights (N, R)``,
    ``source_particles (N, R, S, 2)``, ``source_weights (N, R, S)`` (linear, normalised).
    """
    x = np.asarray(robot_particles, dtype=float)
    s = np.asarray(source_particles, dtype=float)
    w = np.asarray(robot_weights, dtype=float)
    ws = np.asarray(source_weights, dtype=float)
    return stop_probability_xy(x[..., 0], x[..., 1], w, s[..., 0], s[..., 1], ws, radius)
