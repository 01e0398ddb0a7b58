"""Approach slots: how a large team reaches the stop radius without jamming.

Beyond the paper (K <= 3). A robot stops for good on the first cycle it is within
``stop_radius`` of the source, so the robots stop on a ring of radius
rho = ``stop_radius - step_length / 2`` around it (:func:`slass_env.model.scenario.slot_ring_radius`),
and a robot stopped there forbids the arc within d_min of it to the others. Robots that
arrive where the information objective leads them park at random places on that ring; once
the free arcs left between parked robots are all shorter than 2 d_min, the robots still
moving can never enter: the team jams (with the paper's 5 m radius this happened at
K >= 5). With fewer robots than :func:`random_arrival_capacity` that cannot happen
whatever the arrival order, and the controller is left as it is.

With more, the robots near the source take **slots**: K headings equally spaced around the
source estimate (the phase fitted to the stopped robots' bearings, :func:`slot_phase`, or
before any has stopped the bearing of the robot nearest the source), each stopped robot
holding the slot nearest its bearing. Every moving
robot within the approach zone (``stop_radius + d_min + 2 step_length`` of the source
estimate, once the source estimate's spread is below d_min) takes the free slot nearest
in angle (the nearest robot choosing first) and moves to it: along the outer ring of radius
``stop_radius + d_min`` (clear of every stopped robot) until it is in front of its slot,
then straight in. The d_min projection (eq. 12) still applies to the result.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from slass_env.model.scenario import slot_ring_radius


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def random_arrival_capacity(stop_radius: float, d_min: float, step_length: float) -> int:
    """The largest team that cannot jam on the stop ring, whatever the arrival order.

    A robot parked on the ring (radius rho) forbids the others the headings within
    delta = 2 asin(d_min / (2 rho)) of its own; n - 1 parked robots forbid at most
    2 delta (n - 1) of the circle, so a free heading is left for the n-th while
    (n - 1) 2 delta < 2 pi: n = floor(pi / delta) + 1 (4 robots on the paper's 5 m ring).
    """
    rho = slot_ring_radius(stop_radius, step_length)
    if 2 * rho <= d_min:
        return 1
    delta = 2.0 * math.asin(d_min / (2.0 * rho))
    return int(math.floor(math.pi / delta - 1e-9)) + 1


def slots_needed(num_robots: int, stop_radius: float, d_min: float, step_length: float) -> bool:
    """Whether a team of ``num_robots`` needs approach slots (more than :func:`random_arrival_capacity`)."""
    return num_robots > random_arrival_capacity(stop_radius, d_min, step_length)


def slot_phase(bearing: np.ndarray, stopped: np.ndarray, mover_dist: np.ndarray, k: int) -> float:
    """The bearing of slot 0: fitted to every stopped robot's bearing, the circular mean of
    ``k * bearing`` divided by ``k`` (one stopped robot: its own bearing, modulo the slot
    spacing), so that it neither depends on the robots' indices nor jumps when another robot
    stops (it moves by that robot's arrival error / the number stopped); before any has
    stopped, the bearing of the nearest mover (``mover_dist``: inf for robots not in the zone)."""
    if stopped.any():
        z = np.sum(np.exp(1j * k * bearing[stopped]))
        if abs(z) > 1e-9:
            return float(np.angle(z)) / k
        return float(bearing[np.flatnonzero(stopped)[0]])  # evenly spread: any of them fits
    return float(bearing[int(np.argmin(mover_dist))])


def _zone_radius(stop_radius: float, d_min: float, step_length: float) -> float:
    """The approach zone's radius about the source estimate: the outer ring and two steps."""
    return stop_radius + d_min + 2.0 * step_length


def near_the_zone(
    robots: np.ndarray,
    source: np.ndarray,
    source_spread: float,
    stopped: np.ndarray,
    stop_radius: float,
    d_min: float,
    step_length: float,
) -> bool:
    """False only when :func:`approach_directions` would find no moving robot in its zone:
    a cheap test before it (Python floats on K robots, a 1e-6 m margin on the zone's radius),
    so that a caller pays for the slots only near the source."""
    if not source_spread < d_min:
        return False
    reach = _zone_radius(stop_radius, d_min, step_length) + 1e-6
    sx, sy = float(source[0]), float(source[1])
    for r in range(len(stopped)):
        if not stopped[r] and math.hypot(float(robots[r][0]) - sx, float(robots[r][1]) - sy) < reach:
            return True
    return False


def approach_directions(
    robots: np.ndarray,
    source: np.ndarray,
    source_spread: float,
    stopped: np.ndarray,
    stop_radius: float,
    d_min: float,
    step_length: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Slot headings of the moving robots in the approach zone.

    ``robots (K, 2)`` are the estimated robot positions, ``source (2,)`` the source
    estimate and ``source_spread`` its RMS spread (m, sqrt of the trace of its covariance).
    Returns ``(directions (K, 2), in_zone (K,))``: unit directions for the robots that
    take a slot (``in_zone``), zero rows for the others (which keep their controller's
    control). Nobody is in the zone while the source spread is d_min or more.
    """
    k = robots.shape[0]
    directions = np.zeros((k, 2))
    stopped = np.asarray(stopped, dtype=bool)
    rel = robots - source[None, :]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    outer = stop_radius + d_min
    in_zone = ~stopped & (dist < _zone_radius(stop_radius, d_min, step_length)) & (source_spread < d_min)
    if not in_zone.any():
        return directions, in_zone
    slots = cast(
        np.ndarray,
        _wrap(slot_phase(bearing, stopped, np.where(in_zone, dist, np.inf), k) + 2.0 * np.pi * np.arange(k) / k),
    )
    taken = np.zeros(k, dtype=bool)
    for r in np.flatnonzero(stopped):
        gap = np.abs(_wrap(slots - bearing[r]))
        gap[taken] = np.inf
        taken[int(np.argmin(gap))] = True
    rho = slot_ring_radius(stop_radius, step_length)
    for r in np.flatnonzero(in_zone)[np.argsort(dist[in_zone], kind="stable")]:
        gap = np.abs(_wrap(slots - bearing[r]))
        if taken.all():  # more movers than free slots: cannot happen with K slots, kept safe
            taken[:] = False
        gap[taken] = np.inf
        s = int(np.argmin(gap))
        taken[s] = True
        delta = float(_wrap(slots[s] - bearing[r]))
        if abs(delta) * max(dist[r], rho) <= step_length:
            target = source + rho * np.array([math.cos(slots[s]), math.sin(slots[s])])
        else:  # along the outer ring, at most two steps of arc toward the slot
            turn = math.copysign(min(abs(delta), 2.0 * step_length / outer), delta)
            target = source + outer * np.array([math.cos(bearing[r] + turn), math.sin(bearing[r] + turn)])
        d = target - robots[r]
        norm = math.hypot(d[0], d[1])
        directions[r] = d / norm if norm > 0 else 0.0
    return directions, in_zone
