"""The scenario of an episode: where the robots start and where the source is.

A :class:`Scenario` is data the task core owns: the config says how to make one
(a fixed source, or ``source_position="random"``), :func:`slass_env.model.episode.draw_scenario` makes the one of
an episode from the reset's generator and the reset's ``options`` (per-episode
``source_position`` / ``robot_starts`` overrides, validated like the config).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The paper's robot start positions for robots 1..3 (section IV).
PAPER_STARTS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (5.0, 0.0), (0.0, 5.0))

#: ``source_position="random"``: a source drawn at every reset.
RANDOM = "random"

#: Largest accepted length or coordinate magnitude (m): larger values overflow in the
#: squared distances of the filters and the MI objective.
MAX_LENGTH = 1e7

#: Reset options a user may pass (``env.reset(options={...})``).
OPTION_NAMES = ("source_position", "robot_starts")

#: Candidates drawn per attempt and attempts made for a random source.
_CANDIDATES, _ATTEMPTS = 64, 64


def default_starts(num_robots: int, spacing: float = 5.0) -> tuple[tuple[float, float], ...]:
    """Start positions: the paper's three, then for K > 3 a lattice continuing them.

    Robots 4, 5, ... fill the square lattice of ``spacing`` (5 m) near the origin in order
    of distance from it: (5, 5), (10, 0), (0, 10), (10, 5), (5, 10), ... All starts are at
    least 5 m apart, above the paper's d_min = 4 m.
    """
    if num_robots <= len(PAPER_STARTS):
        return PAPER_STARTS[:num_robots]
    n = int(np.ceil(np.sqrt(num_robots))) + 1  # the (n+1) x (n+1) corner of the lattice holds enough cells
    # square by square (side 2, 3, ...), each square's new cells nearest the origin first
    cells = sorted(
        ((i, j) for i in range(n + 1) for j in range(n + 1)),
        key=lambda c: (max(2, c[0], c[1]), c[0] ** 2 + c[1] ** 2, -c[0]),
    )
    starts = list(PAPER_STARTS)
    for i, j in cells:
        p = (spacing * i, spacing * j)
        if p not in starts[:3]:
            starts.append(p)
        if len(starts) == num_robots:
            break
    return tuple(starts)


#: The paper's stop radius (section IV), m.
PAPER_STOP_RADIUS = 5.0

#: Room (m) beyond d_min between two neighbouring approach slots on the stop ring.
SLOT_SLACK = 0.5

#: The same room under ``separation="chance"``: the safety filter parks a robot only where
#: its belief puts it d_min from every stopped one with probability 1 - delta, so a slot
#: needs room for the robots' relative localisation error and the control error too.
CHANCE_SLOT_SLACK = 1.5


def slot_slack(separation: str) -> float:
    """The slots' room beyond d_min for ``SLASSConfig.separation``: :data:`SLOT_SLACK`, or
    :data:`CHANCE_SLOT_SLACK` for ``"chance"``."""
    return CHANCE_SLOT_SLACK if separation == "chance" else SLOT_SLACK


def slot_ring_radius(stop_radius: float, step_length: float) -> float:
    """Radius of the ring on which robots stop: ``stop_radius - step_length / 2``.

    A robot stops on the first cycle it is within ``stop_radius``; it moves ``step_length``
    a cycle, so it stops between ``stop_radius - step_length`` and ``stop_radius`` from the
    source, in the middle on average.
    """
    return max(float(stop_radius) - 0.5 * float(step_length), 0.0)


def default_stop_radius(
    num_robots: int, d_min: float = 4.0, step_length: float = 1.0, slack: float = SLOT_SLACK
) -> float:
    """The stop radius of a team of ``num_robots``: the paper's 5 m while it can hold them.

    Robots stop where they enter the stop disc, on the ring of :func:`slot_ring_radius`,
    so a team fits only if K robots fit on that ring ``d_min`` apart (plus
    :data:`SLOT_SLACK` for localisation error): chord 2 rho sin(pi / K) >= d_min + slack.
    With the paper's 5 m and d_min = 4 that holds up to K = 6; a larger team gets the
    smallest radius whose ring holds it (K = 7: 5.69 m, 8: 6.38 m, 10: 7.78 m), otherwise
    success (every robot within the radius) would be impossible without violating d_min
    (at most 8 points 4 m apart fit in a 5 m disc at all). ``slack``: the room beyond d_min
    (:data:`CHANCE_SLOT_SLACK` under ``separation="chance"``: K = 6: 5.5 m, 7: 6.26, 8: 7.03,
    10: 8.59).
    """
    k = int(num_robots)
    if k < 2:
        return PAPER_STOP_RADIUS
    needed = (float(d_min) + float(slack)) / (2.0 * np.sin(np.pi / k)) + 0.5 * float(step_length)
    return max(PAPER_STOP_RADIUS, round(float(needed), 2))


def finite_lengths(name: str, value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries of at most
    :data:`MAX_LENGTH` m, or a ``ValueError`` naming ``name`` (``what`` says what is expected)."""
    if isinstance(value, str) or _holds_bool(value):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must be {what} (shape {shape}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if np.any(np.abs(arr) > MAX_LENGTH):
        raise ValueError(f"{name} must be within +-{MAX_LENGTH:g} m (larger values overflow), got {value!r}")
    return arr


def _holds_bool(value: Any) -> bool:
    """True for a bool, a bool array, or a (nested) list/tuple holding one: not a length."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype.kind == "b"
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return False


def as_float_tuple(name: str, value: Any, n: int) -> tuple[float, ...]:
    """``value`` as ``n`` finite floats of bounded size, or a ``ValueError`` naming ``name``."""
    return tuple(float(x) for x in finite_lengths(name, value, (n,), f"{n} numbers"))


def min_distance_to(points: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """For each point (N, 2), its distance to the nearest of ``starts`` (K, 2)."""
    return np.hypot(points[:, None, 0] - starts[None, :, 0], points[:, None, 1] - starts[None, :, 1]).min(axis=1)


def check_area(area: Any) -> tuple[float, float, float, float]:
    a = as_float_tuple("area", area, 4)
    if not (a[2] > a[0] and a[3] > a[1]):
        raise ValueError(f"area must be (x_min, y_min, x_max, y_max) with x_max > x_min and y_max > y_min, got {a}")
    return a  # type: ignore[return-value]  # as_float_tuple checked its length


def check_source(name: str, source: Any, area: tuple[float, ...]) -> tuple[float, float]:
    src = as_float_tuple(name, source, 2)
    if not (area[0] <= src[0] <= area[2] and area[1] <= src[1] <= area[3]):
        raise ValueError(f"{name} {src} lies outside area {area}: the source prior is uniform on the area")
    return src  # type: ignore[return-value]  # as_float_tuple checked its length


def check_starts(name: str, starts: Any, num_robots: int) -> tuple[tuple[float, float], ...]:
    """K distinct, finite (x, y) pairs of bounded size."""
    arr = finite_lengths(name, starts, (num_robots, 2), f"{num_robots} (x, y) pairs for num_robots={num_robots}")
    if num_robots > 1:
        d = np.hypot(*(arr[:, None, :] - arr[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        if np.min(d) <= 0.0:
            i, j = np.unravel_index(np.argmin(d), d.shape)
            raise ValueError(
                f"{name}: robots {i} and {j} start on each other at ({float(arr[i, 0]):g}, {float(arr[i, 1]):g})"
            )
    return tuple((float(x), float(y)) for x, y in arr)


#: A random-source setting must leave at least this share of the area feasible, so that
#: rejection sampling finds a source at once (the chance of 4096 misses is below 1e-17).
MIN_FEASIBLE_SHARE = 0.01


def check_random_source_feasible(
    area: Sequence[float], starts: np.ndarray, min_distance: float, stop_radius: float
) -> None:
    """Refuse a random-source setting that cannot be met: ``min_distance`` at most the
    stop radius, or less than :data:`MIN_FEASIBLE_SHARE` of ``area`` at least
    ``min_distance`` from every start (estimated on the centres of a 65 x 65 grid of cells:
    grid points on the area's edges would count a set of zero area, such as the far edge
    alone, as feasible)."""
    if min_distance <= stop_radius:
        raise ValueError(
            f"source_min_distance ({min_distance:g}) must exceed stop_radius ({stop_radius:g}): "
            "a source that close would end the episode at the start"
        )
    x0, y0, x1, y1 = area
    centres = (np.arange(65) + 0.5) / 65
    gx, gy = np.meshgrid(x0 + (x1 - x0) * centres, y0 + (y1 - y0) * centres)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    share = float(np.mean(min_distance_to(grid, starts) >= min_distance))
    if share < MIN_FEASIBLE_SHARE:
        raise ValueError(
            f"source_min_distance ({min_distance:g} m): only {100 * share:.2g} % of area "
            f"{tuple(float(a) for a in area)} is that far from every start (at least "
            f"{100 * MIN_FEASIBLE_SHARE:g} % is needed); lower it or enlarge the area"
        )


def check_starts_clear_of_source(starts: np.ndarray, source: np.ndarray, stop_radius: float) -> None:
    """Refuse starts within the stop radius of the source: the episode would be over at once."""
    d = np.hypot(*(np.asarray(starts) - np.asarray(source)).T)
    if np.any(d <= stop_radius):
        k = int(np.argmax(d <= stop_radius))
        raise ValueError(
            f"robot_starts: robot {k} starts within stop_radius ({stop_radius:g} m) of the source "
            f"({float(source[0]):g}, {float(source[1]):g}): the episode would be over before it begins"
        )


@dataclass(frozen=True)
class Scenario:
    """One episode's ground-truth layout: ``robot_starts (K, 2)`` and ``source_position (2,)`` (m)."""

    robot_starts: np.ndarray
    source_position: np.ndarray

    def to_dict(self) -> dict[str, list]:
        return {"robot_starts": self.robot_starts.tolist(), "source_position": self.source_position.tolist()}


def draw_random_source(
    area: Sequence[float], starts: np.ndarray, min_distance: float, rng: np.random.Generator
) -> np.ndarray:
    """A source uniform over ``area``, at least ``min_distance`` from every start (rejection sampling)."""
    x0, y0, x1, y1 = area
    for _ in range(_ATTEMPTS):
        cand = rng.uniform((x0, y0), (x1, y1), size=(_CANDIDATES, 2))
        ok = np.flatnonzero(min_distance_to(cand, starts) >= min_distance)
        if ok.size:
            return cand[ok[0]].copy()
    raise RuntimeError(f"no source found {min_distance} m from every start after {_ATTEMPTS * _CANDIDATES} draws")
