"""IQM and the two-level (seeds, trials) bootstrap; the learned-agents report from real compare outputs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from experiments import learned_report
from experiments.rl_stats import iqm, mean, seed_trial_bootstrap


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
    from policies.sb3_policy import MODELS_DIR, recommended_model
    from slass_cli.main import main as slass

    runs = tmp_path / "runs"
    specs = []
    for seed in (0, 1):
        run = runs / f"sac_K1_s{seed}"
        run.mkdir(parents=True)
        for ext in (".pt", ".json"):
            shutil.copy(MODELS_DIR / f"sac_K1{ext}", run / f"best_model{ext}")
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


def test_report_refuses_a_folder_that_is_not_a_compare_output(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        learned_report.main(["--results", str(tmp_path), "--out", str(tmp_path / "rep")])
    assert e.value.code == 2 and "not a finished slass compare output" in capsys.readouterr().err


def test_recovery_sweep_table_pools_a_run_group_over_its_seeds():
    """The recovery sweep's table adds, per run group with several training seeds, the pooled
    success with its two-level CI; single policies get no pooled row, and a shipped copy or a
    second checkpoint of a seed is not another seed."""
    from experiments.recovery_sweep import table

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
    from policies.sb3_policy import recommended_agent

    assert learned_report.named("learned", 2) == "learned=" + recommended_agent(2)["model"]
    assert learned_report.named("learned+project", 2) == "learned+project"  # an explicit option: a group of its own
    assert learned_report.named("sac_K1", 1) == "sac_K1"
    assert learned_report.named("learned", 99) == "learned"  # no agent recommended for K = 99
