"""Checks of a policy's numeric options: a ``ValueError`` naming the option, never a number
silently rounded (``iterations=2.5``), a bool taken as a number, or a string compared."""

from __future__ import annotations

import math
import numbers
from typing import Any


def integer_option(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= ``minimum``; refuses bools, non-integral numbers and non-numbers."""
    integral = isinstance(value, numbers.Real) and float(value).is_integer()  # 3 and 3.0, not 2.5 or inf
    if isinstance(value, bool) or not integral or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def real_option(name: str, value: Any, minimum: float, *, strict: bool = False) -> float:
    """``value`` as a finite float >= ``minimum`` (> with ``strict``); refuses bools and non-numbers."""
    number = not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(float(value))
    if not number or ((float(value) <= minimum) if strict else (float(value) < minimum)):
        raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} {minimum}, got {value!r}")
    return float(value)
