"""`SLASSConfig`: every quantity of the paper's model as a named, validated field.

Defaults are the paper's section IV values (see ``shared/paper/SPEC.md``). Invalid values
raise ``ValueError`` naming the field, in the constructor.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The paper's robot start positions for robots 1..3 (section IV).
PAPER_STARTS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (5.0, 0.0), (0.0, 5.0))

#: The paper's particle counts (M_r, M_s) for K = 1, 2, 3 (section IV).
PAPER_PARTICLES: dict[int, tuple[int, int]] = {1: (30, 30), 2: (100, 100), 3: (300, 300)}

ESTIMATORS = ("rbpf", "two_stage")


def default_starts(num_robots: int, spacing: float = 5.0) -> tuple[tuple[float, float], ...]:
    """Start positions: the paper's three, then for K > 3 a lattice continuing them.

    Robots 4, 5, ... fill the square lattice of ``spacing`` (5 m) near the origin in order
    of distance from it: (5, 5), (10, 0), (0, 10), (10, 5), (5, 10), ... All starts are at
    least 5 m apart, above the paper's d_min = 4 m.
    """
    if num_robots <= len(PAPER_STARTS):
        return PAPER_STARTS[:num_robots]
    starts = list(PAPER_STARTS)
    n = 1
    while len(starts) < num_robots:
        n += 1
        cells = [(i, j) for i in range(n + 1) for j in range(n + 1)]
        cells.sort(key=lambda c: (c[0] ** 2 + c[1] ** 2, -c[0]))
        for i, j in cells:
            p = (spacing * i, spacing * j)
            if p not in starts:
                starts.append(p)
            if len(starts) == num_robots:
                break
    return tuple(starts)


def default_particles(num_robots: int) -> tuple[int, int]:
    """(M_r, M_s): the paper's preset for K = 1, 2, 3; (300, 300) for K > 3."""
    return PAPER_PARTICLES.get(num_robots, (300, 300))


@dataclass(frozen=True)
class SLASSConfig:
    """The SLASS model and episode parameters (paper section IV defaults).

    Model
        num_robots: K, number of robots (paper: 1, 2, 3).
        robot_starts: true start positions, K pairs (m). ``None``: :func:`default_starts`.
        source_position: true source position (m), paper (100, 100).
        area: explored area ``(x_min, y_min, x_max, y_max)`` (m); the source prior is
            uniform on it. Paper [0,150] x [0,150].
        alpha0, alpha, sigma_z2: range model z ~ N(alpha0 + alpha r, r sigma_z^2) (eq. 1).
        range_variance_floor: floor of the range variance (m^2) where r -> 0 (eq. 1 is
            singular there); 0.01 m^2, the variance of a 0.1 m range.
        sigma_c2: control error variance per axis (eq. 4); E||n||^2 = 2 sigma_c2 = 0.05.
        sigma_s2: source-particle jitter variance per axis (section IV), 0.1.
        step_length: ||c|| (m per cycle), 1.
        stop_radius: a robot this close to the source stops moving (m), 5.
        d_min: minimum tolerated distance between two robots (eq. 12), 4 m.
        max_cycles: episode length limit, 500 control cycles.

    Belief
        num_robot_particles: M_r; ``None`` follows the paper's preset for ``num_robots``.
        num_source_particles: M_s per robot particle; ``None`` as above.
        estimator: ``"rbpf"`` (the paper's filter, eq. 6-9) or ``"two_stage"`` (the
            benchmark's robot filter followed by a source filter).
        resample_threshold: resample a level when its effective sample size falls below
            this fraction of its particle count; 1.0 (the default) resamples both levels
            on every cycle, as the paper does.

    Reward (team reward by default; see the environments' docstrings)
        reward_progress: weight of the decrease of the mean distance to the source (per m).
        reward_success: bonus when every robot has stopped within ``stop_radius``.
        reward_separation: penalty per robot pair closer than ``d_min`` on a cycle.
        reward_time: penalty per cycle while the episode runs.
        reward_sharing: ``"team"`` (every robot gets the team reward) or ``"individual"``
            (PettingZoo only: each robot gets its own progress and success terms).
    """

    num_robots: int = 2
    robot_starts: tuple[tuple[float, float], ...] | None = None
    source_position: tuple[float, float] = (100.0, 100.0)
    area: tuple[float, float, float, float] = (0.0, 0.0, 150.0, 150.0)
    alpha0: float = 0.0
    alpha: float = 1.0
    sigma_z2: float = 0.1
    range_variance_floor: float = 0.01
    sigma_c2: float = 0.025
    sigma_s2: float = 0.1
    step_length: float = 1.0
    stop_radius: float = 5.0
    d_min: float = 4.0
    max_cycles: int = 500
    num_robot_particles: int | None = None
    num_source_particles: int | None = None
    estimator: str = "rbpf"
    resample_threshold: float = 1.0
    reward_progress: float = 1.0
    reward_success: float = 10.0
    reward_separation: float = 0.0
    reward_time: float = 0.0
    reward_sharing: str = "team"

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        k = self.num_robots
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"num_robots must be an integer >= 1, got {k!r}")
        set_("num_robots", int(k))
        for name in ("num_robot_particles", "num_source_particles"):
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1 (or None for the paper's preset), got {v!r}")
            set_(name, int(v))
        m_r, m_s = default_particles(k)
        if self.num_robot_particles is None:
            set_("num_robot_particles", m_r)
        if self.num_source_particles is None:
            set_("num_source_particles", m_s)

        for name in ("alpha0", "alpha", "sigma_z2", "range_variance_floor", "sigma_c2", "sigma_s2",
                     "step_length", "stop_radius", "d_min", "resample_threshold", "reward_progress",
                     "reward_success", "reward_separation", "reward_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            set_(name, float(v))
        for name in ("sigma_z2", "range_variance_floor", "step_length"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("sigma_c2", "sigma_s2", "stop_radius", "d_min"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.alpha <= 0:
            raise ValueError(f"alpha must be > 0 (ranges grow with distance), got {self.alpha!r}")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise ValueError(f"resample_threshold must be in [0, 1], got {self.resample_threshold!r}")
        mc = self.max_cycles
        if isinstance(mc, bool) or not isinstance(mc, (int, np.integer)) or mc < 1:
            raise ValueError(f"max_cycles must be an integer >= 1, got {mc!r}")
        set_("max_cycles", int(mc))
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.reward_sharing not in ("team", "individual"):
            raise ValueError(f"reward_sharing must be 'team' or 'individual', got {self.reward_sharing!r}")

        area = _as_float_tuple("area", self.area, 4)
        if not (area[2] > area[0] and area[3] > area[1]):
            raise ValueError(f"area must be (x_min, y_min, x_max, y_max) with x_max > x_min and y_max > y_min, got {area}")
        set_("area", area)
        src = _as_float_tuple("source_position", self.source_position, 2)
        set_("source_position", src)
        if not (area[0] <= src[0] <= area[2] and area[1] <= src[1] <= area[3]):
            raise ValueError(f"source_position {src} lies outside area {area}: the source prior is uniform on the area")

        starts = default_starts(k) if self.robot_starts is None else self.robot_starts
        try:
            arr = np.asarray(starts, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"robot_starts must be {k} (x, y) pairs, got {starts!r}") from None
        if arr.shape != (k, 2):
            raise ValueError(f"robot_starts must have shape ({k}, 2) for num_robots={k}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("robot_starts must be finite")
        set_("robot_starts", tuple((float(x), float(y)) for x, y in arr))
        d_src = np.hypot(arr[:, 0] - src[0], arr[:, 1] - src[1])
        if np.any(d_src <= self.stop_radius):
            raise ValueError(
                f"robot_starts: robot {int(np.argmax(d_src <= self.stop_radius))} starts within stop_radius "
                f"({self.stop_radius} m) of the source: the episode would be over before it begins")
        if k > 1:
            diff = arr[:, None, :] - arr[None, :, :]
            d = np.hypot(diff[..., 0], diff[..., 1])
            np.fill_diagonal(d, np.inf)
            if np.min(d) <= 0.0:
                i, j = np.unravel_index(np.argmin(d), d.shape)
                raise ValueError(f"robot_starts: robots {i} and {j} start on each other at {tuple(arr[i])}")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(cls, num_robots: int = 2, **overrides: Any) -> "SLASSConfig":
        """The paper's preset for K = 1, 2, 3 (particle counts 30x30, 100x100, 300x300)."""
        if num_robots not in PAPER_PARTICLES:
            raise ValueError(f"num_robots: the paper's presets are K = 1, 2, 3, got {num_robots!r}")
        m_r, m_s = PAPER_PARTICLES[num_robots]
        kwargs = dict(num_robots=num_robots, num_robot_particles=m_r, num_source_particles=m_s)
        kwargs.update(overrides)
        return cls.from_kwargs(**kwargs)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "SLASSConfig":
        """Build from keyword arguments, rejecting unknown names with a ``ValueError``."""
        names = cls.field_names()
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise ValueError(f"unknown SLASSConfig field(s): {unknown}; known fields: {list(names)}")
        return cls(**kwargs)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls) if not f.name.startswith("_"))

    def replace(self, **changes: Any) -> "SLASSConfig":
        """A copy with some fields changed (validated again)."""
        return type(self).from_kwargs(**{**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict of the fields (JSON-serialisable)."""
        out = {}
        for name in self.field_names():
            v = getattr(self, name)
            if isinstance(v, tuple):
                v = [list(x) if isinstance(x, tuple) else x for x in v]
            out[name] = v
        return out

    # ------------------------------------------------------------------ derived arrays
    @property
    def starts_array(self) -> np.ndarray:
        """Robot starts as a new (K, 2) float array."""
        return np.array(self.robot_starts, dtype=float)

    @property
    def source_array(self) -> np.ndarray:
        """Source position as a new (2,) float array."""
        return np.array(self.source_position, dtype=float)

    @property
    def area_diagonal(self) -> float:
        x0, y0, x1, y1 = self.area
        return float(math.hypot(x1 - x0, y1 - y0))


def _as_float_tuple(name: str, value: Any, n: int) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{name} must be {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return tuple(float(x) for x in arr)
