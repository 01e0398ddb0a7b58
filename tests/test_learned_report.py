"""IQM and the two-level (seeds, trials) bootstrap; the learned-agents report from real compare outputs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from slass_lab.experiments import learned_report
from slass_lab.experiments.rl_stats import iqm, mean, seed_trial_bootstrap


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)  # 3, 4, 5, 6
    assert iqm(np.array([0.0, 1.0, 1.0, 1.0, 100.0, -100.0, 1.0, 1.0])) == pytest.approx(1.0)
    assert np.isnan(iqm(np.array([])))


def test_bootstrap_ci_reflects_the_spread_between_seeds():
    rng = np.random.default_rng(0)
    agreeing = [rng.random(100) < 0.5 for _ in range(3)]
    disagreeing = [np.zeros(100), np.ones(100), np.ones(100)]
    p1, lo1, hi1 = seed_trial_bootstrap(agreeing, mean)
    p2, lo2, hi2 = seed_trial_bootstrap(disagreeing, mean)
    assert lo1 <= p1 <= hi1 and lo2 <= p2 <= hi2
    assert hi2 - lo2 > 3 * (hi1 - lo1)  # seeds that disagree make a wide interval
    assert p2 == pytest.approx(2 / 3)
    # the level: seeds (0s, 1s, 1s) resample to a mean of 0, 1/3, 2/3, 1 with probabilities
    # 1/27, 6/27, 12/27, 8/27 (a constant seed is its own trial resample), so the 95 % CI's tails
    # (2.5 % each) are 0 and 1, and the 80 % CI's lower tail (10 %) is 1/3
    assert seed_trial_bootstrap(disagreeing, mean)[1:] == (0.0, 1.0)
    assert seed_trial_bootstrap(disagreeing, mean, confidence=0.8)[1:] == pytest.approx((1 / 3, 1.0))
    values = [rng.normal(size=50) for _ in range(3)]
    assert seed_trial_bootstrap(values, seed=1) == seed_trial_bootstrap(values, seed=1)  # seeded
    assert seed_trial_bootstrap(values, seed=1) != seed_trial_bootstrap(values, seed=2)


def test_bootstrap_refuses_bad_arguments():
    with pytest.raises(ValueError, match="values_by_seed"):
        seed_trial_bootstrap([])
    with pytest.raises(ValueError, match="replicates"):
        seed_trial_bootstrap([np.ones(3)], replicates=0)
    with pytest.raises(ValueError, match="confidence"):
        seed_trial_bootstrap([np.ones(3)], confidence=1.0)
    assert np.isnan(seed_trial_bootstrap([np.array([])])[1])


def test_report_groups_agents_by_run_and_seed(tmp_path):
    pytest.importorskip("torch")
    from helpers import ARCHIVE

    from policies.learned.names import recommended_model
    from slass_lab.cli.main import main as slass

    runs = tmp_path / "runs"
    specs = []
    for seed in (0, 1):
        run = runs / f"sac_K1_s{seed}"
        run.mkdir(parents=True)
        for ext in (".pt", ".json"):
            shutil.copy(ARCHIVE / f"sac_K1{ext}", run / f"best_model{ext}")
        history = [{"timestep": t, "paper": {"success_rate": 0.1 * t / 1000 + 0.1 * seed},
                    "random_source": {"success_rate": 0.05 * t / 1000}} for t in (1000, 2000, 3000)]  # fmt: skip
        (run / "metadata.json").write_text(json.dumps({"eval_history": history}))
        specs.append(f"sb3:{run / 'best_model.pt'}")
    out = tmp_path / "cmp"
    code = slass(["compare", "--policies", ",".join(["flocking", "learned", *specs]), "--robots", "1", "--trials", "3",
                  "--cycles", "40", "--source", "random", "--out", str(out), "--no-progress"])  # fmt: skip
    assert code == 0
    assert learned_report.main(["--results", str(out), "--runs", str(runs), "--out", str(tmp_path / "rep")]) == 0
    rows = json.loads((tmp_path / "rep" / "report.json").read_text())["rows"]
    groups = {r["group"]: r for r in rows}
    # "learned" is named by the model recommended for K = 1 (recommended.json), so the report says which agent ran
    learned = f"learned={recommended_model(1)}"
    assert set(groups) == {"flocking", "sac_K1", learned}
    assert groups[learned]["trials_per_seed"] == [3]
    assert groups["sac_K1"]["seeds"] == [0, 1] and groups["sac_K1"]["trials_per_seed"] == [3, 3]
    assert groups["flocking"]["seeds"] == [0]
    point, low, high = groups["sac_K1"]["success_rate"]
    assert 0 <= low <= point <= high <= 1
    assert (tmp_path / "rep" / "learning_curves_K1.png").stat().st_size > 10_000
    assert "| random | 1 | sac_K1 | 2 |" in (tmp_path / "rep" / "report.md").read_text()
    assert (tmp_path / "rep" / "success_map_K1.png").stat().st_size > 10_000
    # a folder given twice: its trials replace themselves (a rerun folder replaces an older one's trials)
    assert learned_report.main(["--results", str(out), str(out), "--out", str(tmp_path / "rep2")]) == 0
    rows = json.loads((tmp_path / "rep2" / "report.json").read_text())["rows"]
    assert {r["group"]: r["trials_per_seed"] for r in rows} == {"flocking": [3], "sac_K1": [3, 3], learned: [3]}


#: A hand-made compare output (K = 2, max_cycles 6): per policy, its trials as (success, the source
#: error of every cycle, the min separation of every cycle). A success's cycles to finish is its
#: number of cycles, a failure's max_cycles (as ``slass compare`` writes them).
INF = float("inf")
HAND_MADE = {
    "sb3:runs/v2/ppo_K2_s0/best_model.pt": [  # seed 0: three successes
        (1, [30, 12, 2.0], [INF, 3.0, 5.0]),
        (1, [40, 20, 8, 1.0], [INF, 2.0, 3.5, 6.0]),
        (1, [35, 15, 9, 4, 0.5], [INF, 6, 7, 8, 9]),
    ],
    "sb3:runs/v2/ppo_K2_s1/best_model.pt": [  # seed 1: one success in five
        (1, [25, 3.0], [INF, 1.0]),
        (0, [50, 45, 40, 35, 30, 20], [INF, 5, 5, 5, 5, 5]),
        (0, [45, 30, 20, 10, 8, 6], [INF, 3, 3, 3, 5, 5]),
        (0, [60, 50, 40, 30, 20, 11], [INF, 4.0, 4.0, 5, 5, 5]),  # exactly d_min is not closer than d_min
        (0, [70, 60, 55, 50, 40, 30], [INF, 1, 1, 1, 1, 1]),
    ],
    "mi": [
        (1, [28, 10, 1.5], [INF, 2, 2]),
        (1, [33, 14, 6, 2.5], [INF, 5, 3.9, 5]),
        (0, [40, 35, 30, 25, 20, 15], [INF, 5, 5, 5, 5, 0.5]),
        (1, [26, 4.0], [INF, 6]),
    ],
}


def write_hand_made_compare_output(folder) -> None:
    """``results.csv`` (one row per trial and cycle, the real columns) and the ``summary.json``
    that ``learned_report.main`` requires of a finished compare output (only its meta's source setting is read)."""
    import csv

    from slass_lab.experiments.storage import columns_for

    folder.mkdir()
    with open(folder / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns_for(2))
        w.writeheader()
        for policy, trials in HAND_MADE.items():
            for trial, (success, errors, seps) in enumerate(trials):
                n = len(errors)
                for cycle, (error, sep) in enumerate(zip(errors, seps, strict=True)):
                    w.writerow(
                        {
                            "policy": policy, "robots": 2, "trial": trial, "seed": 1000 + trial, "max_cycles": 6,
                            "trial_id": f"{trial:016x}", "source_x": 100.0 + trial, "source_y": 50.0, "cycle": cycle,
                            "source_error": error, "min_separation": sep, "decision_ms": 2.0 * (cycle + 1),
                            "planned_feasible": 1, "done": int(bool(success) and cycle == n - 1), "success": success,
                            "cycles_to_finish": n if success else 6, "trial_wall_s": 0.1, "trial_cpu_s": 0.1,
                            "distance_0": 90.0, "x_0": 10.0, "y_0": 10.0, "distance_1": 80.0, "x_1": 20.0, "y_1": 10.0,
                        }
                    )  # fmt: skip
    summary = {"meta": {"source_setting": "paper", "cells": [[policy, 2] for policy in HAND_MADE]}, "cells": []}
    (folder / "summary.json").write_text(json.dumps(summary))


def iqm_by_hand(values) -> float:
    """The mean of the middle half: drop the lowest and the highest floor(n / 4) values."""
    x = sorted(values)
    cut = len(x) // 4
    return float(np.mean(x[cut : len(x) - cut]))


def test_report_numbers_pool_the_seeds_trials(tmp_path):
    """The report's point estimates, from values written by hand. How ``learned_report`` defines them:
    a trial's success, cycles to finish and final error are those of its last row in results.csv
    (the last cycle); its close count is the number of its cycles with a finite min_separation < d_min
    (4 m, strictly); a group's point estimate is the statistic over the trials of all its training
    seeds pooled (concatenated, not a mean of per-seed statistics): the mean for success and close
    cycles, the IQM for cycles to finish (of the successes only) and for final error."""
    write_hand_made_compare_output(tmp_path / "cmp")
    assert learned_report.main(["--results", str(tmp_path / "cmp"), "--out", str(tmp_path / "rep")]) == 0
    rows = {r["group"]: r for r in json.loads((tmp_path / "rep" / "report.json").read_text())["rows"]}
    assert set(rows) == {"ppo_K2", "mi"}
    groups = {"ppo_K2": [p for p in HAND_MADE if p.startswith("sb3:")], "mi": ["mi"]}
    expected = {}
    for group, policies in groups.items():
        trials = [t for p in policies for t in HAND_MADE[p]]  # the seeds pooled
        expected[group] = {
            "success_rate": np.mean([ok for ok, _, _ in trials]),
            "cycles_to_finish_iqm": iqm_by_hand([len(errors) for ok, errors, _ in trials if ok]),
            "final_error_iqm_m": iqm_by_hand([errors[-1] for _, errors, _ in trials]),
            "close_cycles_per_trial": np.mean([sum(s < 4.0 for s in seps) for _, _, seps in trials]),
            "decision_ms": np.mean([np.mean([2.0 * (c + 1) for c in range(len(errors))]) for _, errors, _ in trials]),
        }
    # by hand: ppo_K2 4 of 8 succeed (seed 0 alone: 3 of 3); cycles of the successes 2 [3 4] 5 -> 3.5 (seed 0
    # alone: 4); final errors 0.5 1 [2 3 6 11] 20 30 -> 5.5 (the first cycles': 42.5); close cycles
    # 1+2+0 + 1+0+3+0+5 = 12 in 8 trials (with >= d_min: 18). mi: 3 of 4; cycles 2 3 4 -> 3; errors 1.5 [2.5 4] 15
    by_hand = {
        "ppo_K2": {"success_rate": 0.5, "cycles_to_finish_iqm": 3.5, "final_error_iqm_m": 5.5,
                   "close_cycles_per_trial": 1.5},
        "mi": {"success_rate": 0.75, "cycles_to_finish_iqm": 3.0, "final_error_iqm_m": 3.25,
               "close_cycles_per_trial": 1.0},
    }  # fmt: skip
    for group, stats in by_hand.items():
        assert {k: expected[group][k] for k in stats} == pytest.approx(stats)
    assert rows["ppo_K2"]["seeds"] == [0, 1] and rows["ppo_K2"]["trials_per_seed"] == [3, 5]
    assert rows["ppo_K2"]["per_seed_success"] == pytest.approx([1.0, 0.2])
    for group, stats in expected.items():
        assert rows[group]["setting"] == "paper" and rows[group]["robots"] == 2
        for field, value in stats.items():
            point, low, high = rows[group][field]
            assert point == pytest.approx(value), (group, field)
            assert low <= point <= high, (group, field)


def test_report_refuses_a_folder_that_is_not_a_compare_output(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        learned_report.main(["--results", str(tmp_path), "--out", str(tmp_path / "rep")])
    assert e.value.code == 2 and "not a finished slass compare output" in capsys.readouterr().err


def test_the_recovery_studys_table_pools_a_run_group_over_its_seeds():
    """The recovery study's table adds, per run group with several training seeds, the pooled
    success with its two-level CI; single policies get no pooled row, and a shipped copy or a
    second checkpoint of a seed is not another seed."""
    from slass_lab.experiments.studies.recovery import table

    a, b = "sb3:runs/v2/ppo_x_K1_s0/best_model.pt", "sb3:runs/v2/ppo_x_K1_s1/best_model.pt"
    shipped, final = "sb3:ppo_x_K1", "sb3:runs/v2/ppo_x_K1_s1/final_model.pt"
    outcomes = ((a, (1, 1, 1)), (b, (1, 0, 0)), ("mi", (1, 1, 1)), (shipped, (0, 0, 0)), (final, (0, 0, 0)))
    rows = [
        {"policy": p, "recovery": rec, "trial": t, "success": ok, "final_error": 1.0, "recoveries": 0}
        for p, oks in outcomes
        for rec in (False, True)
        for t, ok in enumerate(oks)
    ]
    md = table(rows, ["mi", a, b, shipped, final])
    assert "| ppo_x_K1 | off | 2 | 6 | 67 % |" in md and "| ppo_x_K1 | on | 2 | 6 | 67 % |" in md
    assert "| mi | off | 3 |" not in md.split("pooled")[1]  # one policy is not pooled
    assert "pooled" not in table(rows, ["mi", a, shipped])  # one run seed (and its shipped copy)


def test_a_learned_group_is_named_by_its_recommended_model_and_others_are_kept():
    from policies.learned.names import recommended_agent

    assert learned_report.named("learned", 2) == "learned=" + recommended_agent(2)["model"]
    assert learned_report.named("learned+project", 2) == "learned+project"  # an explicit option: a group of its own
    assert learned_report.named("sac_K1", 1) == "sac_K1"
    assert learned_report.named("learned", 99) == "learned"  # no agent recommended for K = 99


def test_report_refuses_an_unreadable_compare_output_and_a_missing_runs_folder(tmp_path, capsys):
    folder = tmp_path / "cmp"
    folder.mkdir()
    (folder / "results.csv").write_text("policy,robots,trial\nmi,1,0\n")  # a header without the compare columns
    for summary, needle in [("{}", "KeyError"), ("not json", "JSONDecodeError"), ('{"meta": {}}', "KeyError")]:
        (folder / "summary.json").write_text(summary)
        with pytest.raises(SystemExit) as e:
            learned_report.main(["--results", str(folder), "--out", str(tmp_path / "rep")])
        assert e.value.code == 2 and needle in capsys.readouterr().err
    (folder / "results.csv").write_text("policy,robots,trial,cycle\n")  # no trial at all
    with pytest.raises(SystemExit) as e:
        learned_report.main(["--results", str(folder), "--out", str(tmp_path / "rep")])
    assert e.value.code == 2 and "no trial" in capsys.readouterr().err
    assert not (tmp_path / "rep").exists()
