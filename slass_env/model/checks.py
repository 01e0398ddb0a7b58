"""Input checks shared by the filters (controls, ranges) and the environments (actions).

Each returns a clean float array or raises ``ValueError`` naming the input; nothing is
changed before it returns.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .geometry import num_pairs

#: Largest accepted magnitude of a control or a position component (m): beyond it the
#: squares in the distance computations overflow float64.
MAX_COORDINATE = 1e150


def check_array(name: str, value: ArrayLike | None, shape: tuple, hint: str = "", *, finite: bool = True) -> np.ndarray:
    """``value`` as a finite float array of ``shape``, or a ``ValueError`` naming ``name``.

    Only real numbers pass: integers and floats; booleans, complex, datetime, timedelta,
    string and object arrays are refused. ``hint`` is appended to the shape message.
    ``finite=False`` lets NaN and inf through, for the caller to judge.
    """
    a = np.asarray(value)
    if a.dtype == object or a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a real numeric array of shape {shape}, got dtype {a.dtype}")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}{hint}, got {a.shape}")
    a = a.astype(float)
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (got NaN or inf): {a.tolist()}")
    return a


def check_seed(name: str, seed: object) -> int | None:
    """``seed`` as a Python int >= 0 (a numpy integer too), or None; else a ``ValueError`` naming ``name``."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"{name} must be an integer >= 0 or None, got {seed!r}")
    return None if seed is None else int(seed)


def check_controls(controls: ArrayLike, num_robots: int) -> np.ndarray:
    """(K, 2) finite float controls of bounded size, or ``ValueError`` naming ``controls``."""
    c = check_array("controls", controls, (num_robots, 2))
    if np.any(np.abs(c) > MAX_COORDINATE):
        raise ValueError(f"controls must be at most {MAX_COORDINATE:g} m per component, got {c.tolist()}")
    return c


def check_ranges(
    source_ranges: ArrayLike, robot_ranges: ArrayLike | None, num_robots: int
) -> tuple[np.ndarray, np.ndarray]:
    """Validate the ranges of one cycle: ``source_ranges (K,)``, ``robot_ranges (K(K-1)/2,)``.

    Negative values are legitimate samples of the Gaussian model near r = 0 and pass.
    ``robot_ranges`` may be ``None`` for a single robot.
    """
    p = num_pairs(num_robots)
    if robot_ranges is None and p == 0:
        robot_ranges = np.zeros(0)
    return (
        check_array("source_ranges", source_ranges, (num_robots,), f" for {num_robots} robots"),
        check_array("robot_ranges", robot_ranges, (p,), f" for {num_robots} robots"),
    )
