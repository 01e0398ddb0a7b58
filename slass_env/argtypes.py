"""argparse value types shared by every command line of the project (stdlib only)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum`` (argparse turns the error into exit code 2)."""
    what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        return v

    parse.__name__ = what.replace(" ", "_")
    return parse


def int_between(minimum: int, maximum: int) -> Callable[[str], int]:
    """An argparse type: an integer in [``minimum``, ``maximum``]."""
    at_least = int_at_least(minimum)

    def parse(text: str) -> int:
        v = at_least(text)
        if v > maximum:
            raise argparse.ArgumentTypeError(f"expected an integer from {minimum} to {maximum}, got {v}")
        return v

    parse.__name__ = f"integer_{minimum}_to_{maximum}"
    return parse


def finite_float(text: str) -> float:
    """An argparse type: a finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not abs(v) < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def csv_list(item: Callable[[str], T], merge: bool = False) -> Callable[[str], list[T]]:
    """An argparse type: comma-separated values of type ``item``, each at most once (a value
    listed twice would count its trials twice and narrow the CIs): refused, or with ``merge``
    kept once, in the order given (as ``slass compare`` does)."""

    def parse(text: str) -> list[T]:
        parts = [p.strip() for p in text.split(",")]
        if not text.strip() or any(not p for p in parts):
            raise argparse.ArgumentTypeError(f"expected comma-separated values, got {text!r}")
        values = []
        for p in parts:
            try:
                values.append(item(p))
            except (ValueError, argparse.ArgumentTypeError) as e:
                raise argparse.ArgumentTypeError(f"{p!r} in {text!r}: {e}") from None
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated and merge:
            return list(dict.fromkeys(values))
        if repeated:
            raise argparse.ArgumentTypeError(f"{text!r} repeats {repeated}: list each value once")
        return values

    parse.__name__ = f"list_of_{getattr(item, '__name__', 'values')}"
    return parse


def source_arg(text: str) -> str | tuple[float, float]:
    """An argparse type for ``--source``: ``random`` or ``X,Y`` (two finite numbers)."""
    if text.strip().lower() == "random":
        return "random"
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'random' or X,Y (two numbers), got {text!r}") from None
    if not all(abs(v) < float("inf") for v in (x, y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y, got {text!r}")
    return (x, y)


#: The most trials per cell a sweep takes (its plan is built in memory before anything runs).
MAX_TRIALS = 100_000

positive_int = int_at_least(1)
nonneg_int = int_at_least(0)
