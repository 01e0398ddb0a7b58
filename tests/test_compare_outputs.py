"""Outputs of ``slass compare`` and ``slass run`` a user relies on: random sources that do
not depend on the set of K in a sweep, a decision-time estimate inside its own CI, result
files others can read, and ``slass run`` with a random source or an unusable --out."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from slass_lab.cli.main import main
from slass_lab.experiments.grid import trial_sources
from slass_lab.experiments.storage import atomic_write
from slass_lab.experiments.summary import summarise_cell


def test_random_sources_do_not_depend_on_the_set_of_k():
    a = trial_sources("random", 0, 6, [1], 500)
    b = trial_sources("random", 0, 6, [1, 5], 500)
    c = trial_sources("random", 0, 6, [2, 3], 500)
    assert a == b == c
    assert len(set(a)) == 6


def test_decision_time_estimate_lies_inside_its_ci():
    rng = np.random.default_rng(0)
    trials = []
    for t in range(30):  # trials of very different lengths and speeds
        n = 5 if t % 2 else 200
        trials.append(
            [
                {
                    "cycle": c,
                    "decision_ms": (50.0 if t % 2 else 1.0) + rng.normal(),
                    "success": True,
                    "cycles_to_finish": n,
                    "source_error": 1.0,
                    "min_separation": 10.0,
                    "planned_feasible": 1,
                }
                for c in range(n + 1)
            ]
        )
    s = summarise_cell(trials, 500, 4.0)
    lo, hi = s["mean_decision_ms_ci"]
    assert lo <= s["mean_decision_ms"] <= hi


def test_result_files_are_readable_by_others(tmp_path):
    path = atomic_write(tmp_path / "results.csv", lambda f: f.write(b"a,b\n"))
    mode = stat.S_IMODE(os.stat(path).st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask and mode & stat.S_IRGRP


def test_slass_run_with_a_random_source(tmp_path, capsys):
    assert (
        main(
            [
                "run",
                "--policy",
                "flocking",
                "--robots",
                "2",
                "--cycles",
                "20",
                "--source",
                "random",
                "--seed",
                "3",
                "--no-progress",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "source position (m)" in out and "[100.0, 100.0]" not in out
    assert (tmp_path / "summary.json").is_file() and list(tmp_path.glob("trajectory_*.png"))


@pytest.mark.parametrize("make_out", ["file", "under_a_file"])
def test_slass_run_refuses_an_unusable_out_before_running(tmp_path, capsys, make_out):
    blocker = tmp_path / "f"
    blocker.write_text("x")
    out = blocker if make_out == "file" else blocker / "sub"
    with pytest.raises(SystemExit) as e:
        main(["run", "--policy", "flocking", "--robots", "1", "--cycles", "400", "--no-progress", "--out", str(out)])
    assert e.value.code == 2
    assert "usage:" in capsys.readouterr().err and blocker.read_text() == "x"
