"""The NLOS and recovery sweeps: they run, write their table, resume from their log, and
drop a line torn by a kill (its trial runs again)."""

from __future__ import annotations

import json

import pytest

from experiments import nlos_sweep, recovery_sweep
from experiments.sweep_log import load_rows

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
