"""The filters' recovery record, reported by the environments in ``info["filter"]``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: The counters of a record, in ``as_dict`` order (``last_gated`` comes between the fourth and fifth).
COUNTS = ("gated_ranges", "weight_resets", "robot_resamples", "source_resamples", "recoveries", "recovery_streak")


def gated_flags(last_gated: Sequence[str], pairs: tuple[np.ndarray, np.ndarray], num_robots: int) -> tuple:
    """A ``last_gated`` list as fixed-shape arrays: ``(source (K,) bool, robot (K,) int64)``,
    the robots whose source range was gated and, per robot, how many of its pair ranges
    (``"robot[p]"``, pair p of ``pairs``) were gated on the latest update."""
    source = np.zeros(num_robots, dtype=bool)
    robot = np.zeros(num_robots, dtype=np.int64)
    for name in last_gated:
        level, index = name[:-1].split("[")
        if level == "source":
            source[int(index)] = True
        else:
            p = int(index)
            robot[pairs[0][p]] += 1
            robot[pairs[1][p]] += 1
    return source, robot


class HealthTable:
    """The records of N filters as arrays: ``counts (N, 6)`` (int64, columns :data:`COUNTS`)
    and ``last_gated`` (N lists). A batched belief counts into it with whole-array
    operations; :class:`FilterHealth` views show one row."""

    def __init__(self, n: int):
        self.counts = np.zeros((n, len(COUNTS)), dtype=np.int64)
        self.last_gated: list[list[str]] = [[] for _ in range(n)]

    def records(self) -> list[FilterHealth]:
        """One :class:`FilterHealth` view per row."""
        return [FilterHealth._view(self, i) for i in range(len(self.last_gated))]

    def clear_gated(self) -> None:
        """Empty every row's ``last_gated`` (a new update begins)."""
        if any(self.last_gated):
            self.last_gated = [[] for _ in self.last_gated]

    def take(self, rows: Sequence[int]) -> HealthTable:
        """A copy of the listed rows (``last_gated`` lists shared)."""
        sub = HealthTable(0)
        sub.counts = self.counts[list(rows)]
        sub.last_gated = [self.last_gated[r] for r in rows]
        return sub

    def put(self, rows: Sequence[int], sub: HealthTable) -> None:
        """Write ``sub``'s rows back into the listed rows (the inverse of :meth:`take`)."""
        self.counts[list(rows)] = sub.counts
        for j, r in enumerate(rows):
            self.last_gated[r] = sub.last_gated[j]


def _counter(j: int, name: str) -> property:
    def get(self) -> int:
        return int(self._table.counts[self._row, j])

    def set_(self, value: int) -> None:
        self._table.counts[self._row, j] = value

    return property(get, set_, doc=f"``{name}`` (an int)")


class FilterHealth:
    """What the filter did about numerical trouble, cumulative since construction.

    ``gated_ranges``: ranges dropped as outliers (no physically possible distance within
    ``gate_sigma`` standard deviations, :func:`~slass_env.belief.likelihood.plausible_ranges`);
    ``weight_resets``: updates whose weights were all non-finite or zero at a level, whose
    update was skipped (previous weights kept); ``robot_resamples``/``source_resamples``:
    resampling events (source: rows resampled); ``last_gated``: the ranges gated on the
    latest update, as ``"source[k]"`` / ``"robot[p]"``; ``recoveries``: re-injections of
    source particles (``SLASSConfig(source_recovery=True)``, always 0 without it);
    ``recovery_streak``: the consecutive cycles, up to the latest, whose source ranges the
    belief failed to explain (the count that fires a re-injection, reset when it does).

    A record made directly holds its own numbers; a batched belief's records are views of
    one row of its :class:`HealthTable` (they keep the numbers of their episode: a new
    episode in that env gets a new record).
    """

    __slots__ = ("_table", "_row")

    def __init__(
        self,
        gated_ranges: int = 0,
        weight_resets: int = 0,
        robot_resamples: int = 0,
        source_resamples: int = 0,
        last_gated: list[str] | None = None,
        recoveries: int = 0,
        recovery_streak: int = 0,
    ):
        self._table, self._row = HealthTable(1), 0
        self._table.counts[0] = (gated_ranges, weight_resets, robot_resamples, source_resamples, recoveries,
                                 recovery_streak)  # fmt: skip
        self._table.last_gated[0] = [] if last_gated is None else last_gated

    @classmethod
    def _view(cls, table: HealthTable, row: int) -> FilterHealth:
        self = cls.__new__(cls)
        self._table, self._row = table, row
        return self

    def _detach(self) -> None:
        """Keep this record's numbers as they are, apart from the table (its row starts anew)."""
        own = HealthTable(1)
        own.counts[0] = self._table.counts[self._row]
        own.last_gated[0] = self._table.last_gated[self._row]
        self._table, self._row = own, 0

    gated_ranges = _counter(0, "gated_ranges")
    weight_resets = _counter(1, "weight_resets")
    robot_resamples = _counter(2, "robot_resamples")
    source_resamples = _counter(3, "source_resamples")
    recoveries = _counter(4, "recoveries")
    recovery_streak = _counter(5, "recovery_streak")

    @property
    def last_gated(self) -> list[str]:
        """The ranges gated on the latest update (a list)."""
        return self._table.last_gated[self._row]

    @last_gated.setter
    def last_gated(self, value: list[str]) -> None:
        self._table.last_gated[self._row] = value

    def record_gated(self, level: str, keep: np.ndarray) -> None:
        """Note the ranges of ``level`` ("source" or "robot") that ``keep`` leaves out."""
        dropped = np.flatnonzero(~keep)
        self.last_gated.extend(f"{level}[{int(k)}]" for k in dropped)
        self.gated_ranges += int(dropped.size)

    def as_dict(self) -> dict:
        return {
            "gated_ranges": self.gated_ranges,
            "weight_resets": self.weight_resets,
            "robot_resamples": self.robot_resamples,
            "source_resamples": self.source_resamples,
            "last_gated": list(self.last_gated),
            "recoveries": self.recoveries,
            "recovery_streak": self.recovery_streak,
        }

    def __eq__(self, other: object) -> bool:
        return isinstance(other, FilterHealth) and self.as_dict() == other.as_dict()

    __hash__ = None  # type: ignore[assignment]  # mutable, as the dataclass it replaces

    def __repr__(self) -> str:
        return "FilterHealth(" + ", ".join(f"{k}={v!r}" for k, v in self.as_dict().items()) + ")"

    def __getstate__(self) -> tuple:
        return (self._table, self._row)

    def __setstate__(self, state: tuple) -> None:
        self._table, self._row = state
