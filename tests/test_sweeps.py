"""The NLOS and recovery sweeps: they run, write their table, resume from their log, and
drop a line torn by a kill (its trial runs again)."""

from __future__ import annotations

import json

import pytest

from slass_lab.experiments import nlos_sweep, recovery_sweep
from slass_lab.experiments.sweep_log import load_rows

pytestmark = pytest.mark.slow  # whole MI / flocking episodes


def test_nlos_sweep_runs_and_resumes(tmp_path, capsys):
    argv = ["--trials", "1", "--probabilities", "0.1", "--likelihoods", "robust", "--out", str(tmp_path)]
    nlos_sweep.main(argv)
    rows = load_rows(tmp_path / "trials.jsonl")
    assert len(rows) == 1 and rows[0]["p"] == 0.1 and rows[0]["likelihood"] == "robust"
    assert "| 0.1 | robust | 1 |" in (tmp_path / "table.md").read_text()
    nlos_sweep.main(argv)  # resumed: nothing left to run
    assert "0 trials to run" in capsys.readouterr().out
    assert len(load_rows(tmp_path / "trials.jsonl")) == 1


def test_recovery_sweep_reruns_a_torn_trial(tmp_path, capsys):
    argv = ["--trials", "1", "--policies", "flocking", "--out", str(tmp_path)]
    recovery_sweep.main(argv)
    log = tmp_path / "trials.jsonl"
    lines = log.read_text().splitlines()
    assert len(lines) == 2  # recovery off and on
    log.write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])  # the last line cut mid-write
    recovery_sweep.main(argv)
    assert "1 trials to run" in capsys.readouterr().out
    rows = load_rows(log)
    assert sorted(r["recovery"] for r in rows) == [False, True]
    assert json.loads(lines[1]) in rows  # the rerun gives the same result (seeded)


def test_team_size_sweep_runs_resumes_and_draws(tmp_path, capsys):
    from slass_lab.experiments import team_size

    argv = ["--robots", "1", "--trials", "1", "--out", str(tmp_path)]
    team_size.main(argv)
    rows = load_rows(tmp_path / "trials.jsonl")
    assert sorted(r["source"] for r in rows) == ["paper", "random"] and rows[0]["stop_radius"] == 5.0
    assert "| paper | 1 | 5 | 1 |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "team_size.png").stat().st_size > 0
    team_size.main(argv)
    assert "0 trials to run" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        team_size.main(["--robots", "x"])
    assert e.value.code == 2


def test_decentralised_sweep_counts_messages(tmp_path):
    from slass_lab.experiments import decentralised

    decentralised.main(["--robots", "2", "--modes", "central,radius 30 m", "--trials", "1", "--out", str(tmp_path)])
    rows = {r["mode"]: r for r in load_rows(tmp_path / "trials.jsonl")}
    assert rows["central"]["bytes_per_robot_cycle"] == 0
    assert rows["radius 30 m"]["bytes_per_robot_cycle"] == 49  # 35 + 4 (K - 1) + 10
    assert 0.0 <= rows["radius 30 m"]["received_per_robot_cycle"] <= 1.0
    assert "| 2 | radius 30 m | 1 |" in (tmp_path / "table.md").read_text()
    with pytest.raises(SystemExit) as e:
        decentralised.main(["--modes", "nope", "--out", str(tmp_path)])
    assert e.value.code == 2


def test_two_stage_budget_sweep_holds_finished_trials_at_their_final_error(tmp_path):
    from slass_lab.experiments import two_stage_budget

    two_stage_budget.main(["--trials", "1", "--cycles", "30", "--out", str(tmp_path)])
    rows = load_rows(tmp_path / "trials.jsonl")
    assert len(rows) == 4
    curve = two_stage_budget.rmse_curve([{"source_error": [3.0, 2.0]}, {"source_error": [4.0, 1.0, 0.0]}], 3)
    assert curve.tolist() == pytest.approx([5 / 2**0.5, (5 / 2) ** 0.5, 2 / 2**0.5, 2 / 2**0.5])


def test_recovery_sweep_with_random_sources_runs_compares_trials(tmp_path):
    """--source random: trial i meets slass compare's source i, and a cell with recovery off
    is slass compare's trial (the same episode); bad policies and sources exit 2."""
    from slass_lab.experiments.grid import trial_sources
    from slass_lab.experiments.trials import TrialSpec, run_trial, trial_seed

    recovery_sweep.main(
        ["--robots", "1", "--policies", "random", "--trials", "2", "--source", "random", "--out", str(tmp_path)]
    )
    rows = load_rows(tmp_path / "trials.jsonl")
    sources = trial_sources("random", 0, 2, [1], recovery_sweep.CYCLES)
    assert sorted((r["trial"], r["recovery"]) for r in rows) == [(0, False), (0, True), (1, False), (1, True)]
    for r in rows:
        assert tuple(r["source"]) == sources[r["trial"]] != (100.0, 100.0)
    for r in (r for r in rows if not r["recovery"]):
        spec = TrialSpec(
            "random", 1, r["trial"], trial_seed(0, r["trial"]), recovery_sweep.CYCLES, source=sources[r["trial"]]
        )
        last = run_trial(spec)["rows"][-1]
        assert (bool(last["success"]), last["cycle"]) == (r["success"], r["cycles"])
    assert "a random source per trial" in (tmp_path / "table.md").read_text()
    argv = [
        "--robots",
        "1",
        "--policies",
        "random,random",
        "--trials",
        "2",
        "--source",
        "random",
        "--out",
        str(tmp_path),
    ]
    recovery_sweep.main(argv)  # resumed (a policy given twice runs once): nothing to run
    assert len(load_rows(tmp_path / "trials.jsonl")) == 4
    recovery_sweep.main([*argv, "--base-seed", "1"])  # other world seeds are other trials
    rows = load_rows(tmp_path / "trials.jsonl")
    assert len(rows) == 8 and len({r["seed"] for r in rows}) == 4
    table_md = (tmp_path / "table.md").read_text()
    assert table_md.count("| random |") == 2 and "| random | off | 2 |" in table_md  # this sweep's trials only
    for bad in (["--policies", "nope"], ["--policies", "sb3:mi_imitation_K2"], ["--source", "500,500"]):
        with pytest.raises(SystemExit) as e:
            recovery_sweep.main(["--robots", "1", "--trials", "1", "--out", str(tmp_path / "bad"), *bad])
        assert e.value.code == 2
    assert not (tmp_path / "bad").exists()  # refused before anything was written
