"""Statistics of a sweep: held curves (the paper's RMSE rule), bootstrap CIs, the summary table."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

#: Bootstrap resamples and the generator seed (the CIs are reproducible).
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0


def held_curve(rows: list[dict], column: str, max_cycles: int) -> np.ndarray:
    """Values of ``column`` for n = 0..max_cycles; after the trial ends its last value is held
    (section IV: "the subsequent RMSE values are set to equal the one computed at the final
    positions")."""
    values = np.array([r[column] for r in sorted(rows, key=lambda r: r["cycle"])], dtype=float)
    out = np.empty(max_cycles + 1)
    n = min(values.size, max_cycles + 1)
    out[:n] = values[:n]
    out[n:] = values[n - 1]
    return out


def rmse_curve(trials: list[list[dict]], max_cycles: int) -> np.ndarray:
    """RMSE over trials of the source estimate error, per cycle, with the hold rule."""
    errs = np.stack([held_curve(t, "source_error", max_cycles) for t in trials])
    return np.sqrt(np.mean(errs**2, axis=0))


def mean_curve(trials: list[list[dict]], column: str, max_cycles: int) -> np.ndarray:
    return np.mean(np.stack([held_curve(t, column, max_cycles) for t in trials]), axis=0)


def bootstrap_ci(
    values: np.ndarray, statistic: Callable[[np.ndarray], float], level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap CI of ``statistic(values)`` (NaN, NaN for no values)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, values.size, size=(BOOTSTRAP_RESAMPLES, values.size))
    stats = np.array([statistic(values[i]) for i in idx])
    lo, hi = np.nanpercentile(stats, [100 * (1 - level) / 2, 100 * (1 + level) / 2])
    return float(lo), float(hi)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def summarise_cell(trials: list[list[dict]], max_cycles: int, d_min: float) -> dict:
    """Summary of one (policy, K) cell over its finished trials."""
    last = [max(t, key=lambda r: r["cycle"]) for t in trials]
    success = np.array([r["success"] for r in last], dtype=float)
    cycles = np.array([r["cycles_to_finish"] for r in last if r["success"]], dtype=float)
    final_err = np.array([r["source_error"] for r in last], dtype=float)
    # one value per trial (its mean decision time), so the estimate and its CI are one statistic
    decision_ms = np.array(
        [np.mean([r["decision_ms"] for r in t if r["cycle"] > 0] or [0]) for t in trials], dtype=float
    )
    min_sep = np.array([min(r["min_separation"] for r in t) for t in trials], dtype=float)
    violating = np.array([sum(r["min_separation"] < d_min for r in t) for t in trials], dtype=float)
    infeasible = np.array([sum(1 - r["planned_feasible"] for r in t) for t in trials], dtype=float)
    out = {
        "trials": len(trials),
        "success_rate": float(success.mean()) if success.size else float("nan"),
        "success_rate_ci": bootstrap_ci(success, np.mean),
        "mean_cycles_to_finish": float(cycles.mean()) if cycles.size else float("nan"),
        "mean_cycles_to_finish_ci": bootstrap_ci(cycles, np.mean),
        "final_rmse_m": _rms(final_err) if final_err.size else float("nan"),
        "final_rmse_ci": bootstrap_ci(final_err, _rms),
        "mean_decision_ms": float(decision_ms.mean()) if decision_ms.size else float("nan"),
        "mean_decision_ms_ci": bootstrap_ci(decision_ms, np.mean),
        "smallest_true_separation_m": float(min_sep.min()) if min_sep.size and np.isfinite(min_sep).any() else None,
        "cycles_below_d_min": int(violating.sum()),
        "planned_infeasible_cycles": int(infeasible.sum()),
        "cpu_s_total": float(sum(t[0].get("trial_cpu_s", 0.0) for t in trials)),
        "wall_s_total": float(sum(t[0].get("trial_wall_s", 0.0) for t in trials)),
    }
    return out


def _fmt_ci(v: float, ci, digits: int = 1, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    scale = 100 if pct else 1
    lo, hi = ci
    unit = " %" if pct else ""
    return f"{v * scale:.{digits}f}{unit} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"


def markdown_table(summary: dict) -> str:
    """The summary as a markdown table (95 % bootstrap CIs in brackets): every cell, with its
    failed trials and the first failure's error line."""
    lines = [
        "| policy | K | trials | errors | success rate | cycles to finish (successes) | final RMSE (m) "
        "| decision (ms) | cycles with true separation < d_min | first error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cell in summary["cells"]:
        s = cell["stats"]
        error = cell.get("first_error", "").replace("|", "\\|")
        if not s.get("trials"):
            stats = "| n/a " * 5
        else:
            stats = (
                f"| {_fmt_ci(s['success_rate'], s['success_rate_ci'], 0, pct=True)} "
                f"| {_fmt_ci(s['mean_cycles_to_finish'], s['mean_cycles_to_finish_ci'])} "
                f"| {_fmt_ci(s['final_rmse_m'], s['final_rmse_ci'], 2)} "
                f"| {_fmt_ci(s['mean_decision_ms'], s['mean_decision_ms_ci'], 2)} "
                f"| {s['cycles_below_d_min'] if cell['robots'] > 1 else 'n/a'} "
            )
        lines.append(f"| {cell['policy']} | {cell['robots']} | {s['trials']} | {cell['errors']} {stats}| {error} |")
    return "\n".join(lines)
