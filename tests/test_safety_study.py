"""The safety study (``slass study safety``): a trial's record, the report's statistics, and its
table on a tiny grid equal to the table the old runner (``python -m slass_lab.experiments.safety``
on its JSONL log) wrote on the same grid (``tests/data/studies/safety.md``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slass_lab.experiments.studies import safety, safety_report
from slass_lab.experiments.studies.runner import build_parser, main
from slass_lab.experiments.trials import run_trial, trial_seed

GOLDEN = Path(__file__).parent / "data" / "studies" / "safety.md"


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


def plan_of(*argv):
    _, subs = build_parser()
    return safety.plan(subs["safety"].parse_args(list(argv)))


def test_a_trials_record_counts_the_true_violations_and_what_the_filter_did():
    spec = next(
        s for s in plan_of("--robots", "2", "--policies", "flocking", "--modes", "chance", "--trials", "1").specs
        if s.source is None
    )  # fmt: skip
    result = run_trial(spec)
    assert "rows" in result, result.get("traceback")
    r = safety.record(spec, result["rows"])
    assert r["policy"] == "flocking" and r["mode"] == "chance" and r["source"] == "paper"
    assert r["seed"] == spec.seed and r["stop_radius"] == 5.0 and 0 < r["cycles"] <= 500
    assert 0 <= r["violation_cycles"] <= r["cycles"] and (r["min_separation"] < 4.0) == (r["violation_cycles"] > 0)
    assert r["safety_adjusted"] >= r["safety_held"] >= 0 and "separation_series" not in r


def test_the_plan_is_the_old_grid_on_the_held_out_seed():
    p = plan_of("--robots", "2,6", "--trials", "2", "--secondary-trials", "1", "--secondary-robots", "2")
    assert {s.seed for s in p.specs if s.trial == 0} == {trial_seed(safety.HELD_OUT_SEED, 0)}
    cells = {(s.policy, s.robots, dict(s.fields).get("separation", "paper"), s.source is None) for s in p.specs}
    assert ("sb3:mi_imitation_any_K+project=1.0+approach", 6, "chance", False) in cells
    assert ("learned", 2, "paper", True) in cells and not any(c[0] == "flocking" and c[1] == 6 for c in cells)
    assert sum(s.policy == "flocking" for s in p.specs) == 1 * 2 * 2  # 1 trial x 2 modes x 2 sources
    assert [s.trial for s in p.specs] == sorted(s.trial for s in p.specs)  # trial-major
    assert all(s.preset == "default" and s.measure == "safety" for s in p.specs)


@pytest.mark.parametrize("argv", [["--policies", "mi,random"], ["--modes", "paper,strict"]])
def test_an_unknown_policy_or_mode_is_a_usage_error_that_writes_nothing(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["safety", *argv, "--out", str(tmp_path / "out")])
    assert e.value.code == 2 and argv[0] in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_the_tables_equal_the_old_runners_on_the_same_grid(tmp_path):
    argv = ["--robots", "2", "--policies", "mi,flocking", "--trials", "2", "--secondary-trials", "1"]
    assert main(["safety", *argv, "--out", str(tmp_path), "--no-progress"]) == 0
    doc = json.loads((tmp_path / "table.json").read_text())
    assert doc["table"] == GOLDEN.read_text()
    assert (tmp_path / "separation.png").stat().st_size > 0 and "base seed 3100" in doc["head"]
