"""The filters' recovery record, reported by the environments in ``info["filter"]``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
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
    """

    gated_ranges: int = 0
    weight_resets: int = 0
    robot_resamples: int = 0
    source_resamples: int = 0
    last_gated: list[str] = field(default_factory=list)
    recoveries: int = 0
    recovery_streak: int = 0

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
