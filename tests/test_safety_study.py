"""The safety study (slass_lab.experiments.safety): a trial's row and the report's statistics."""

from __future__ import annotations

import numpy as np

from slass_lab.experiments import safety, safety_report


def row(policy, k, mode, source, trial, violations, cycles, success=True, min_sep=4.5):
    return {
        "policy": policy, "robots": k, "mode": mode, "source": source, "trial": trial, "success": success,
        "cycles": cycles, "violation_cycles": violations, "min_separation": min_sep, "d_min": 4.0,
    }  # fmt: skip


def test_cells_pair_the_modes_and_pool_the_cycles():
    rows = [
        row("mi", 4, "paper", "paper", 0, 30, 200),
        row("mi", 4, "paper", "paper", 1, 10, 100),
        row("mi", 4, "chance", "paper", 0, 2, 200),
        row("mi", 4, "chance", "paper", 1, 0, 100, min_sep=4.1),
        row("mi", 4, "paper", "paper", 2, 50, 100),  # no chance twin: left out
    ]
    cells = safety_report.paired_cells(rows)
    assert list(cells) == [("mi", 4, "paper")] and [r["trial"] for r in cells[("mi", 4, "paper")]["paper"]] == [0, 1]
    rate, lo, hi = safety_report.violation_rate(cells[("mi", 4, "paper")]["paper"])
    assert rate == 100 * 40 / 300 and lo <= rate <= hi
    assert safety_report.separation_stats(cells[("mi", 4, "paper")]["chance"])[0] == np.median([4.5, 4.1])
    text = safety_report.goals(rows)
    assert "| mi | 4 | 2 | 13.3 -> 0.7" in text and "| yes |" in text


def test_the_goal_names_what_fails():
    rows = [
        row("flocking", 3, "paper", "random", 0, 0, 100),
        row("flocking", 3, "chance", "random", 0, 5, 150, success=True),
    ]
    assert "no: violations, cycles" in safety_report.goals(rows)


def test_a_trial_row_counts_the_true_violations():
    r = safety.run_one("flocking", 2, "chance", "paper", None, 0, safety.HELD_OUT_SEED)
    assert r["mode"] == "chance" and r["stop_radius"] == 5.0 and 0 < r["cycles"] <= 500
    assert 0 <= r["violation_cycles"] <= r["cycles"] and (r["min_separation"] < 4.0) == (r["violation_cycles"] > 0)
    assert r["safety_adjusted"] >= r["safety_held"] >= 0 and "separation_series" not in r
