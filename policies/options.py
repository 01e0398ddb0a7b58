"""Checks of a policy's numeric options: a ``ValueError`` naming the option, never a number
silently rounded (``iterations=2.5``), a bool taken as a number, or a string compared."""

from __future__ import annotations

import math
import numbers
from typing import Any


def integer_option(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= ``minimum``; refuses bools, non-integral numbers and non-numbers."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and float(value).is_integer()):
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def real_option(name: str, value: Any, minimum: float, *, strict: bool = False) -> float:
    """``value`` as a finite float >= ``minimum`` (> with ``strict``); refuses bools and non-numbers."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} {minimum}, got {value!r}")
    if (float(value) <= minimum) if strict else (float(value) < minimum):
        raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} {minimum}, got {value!r}")
    return float(value)
