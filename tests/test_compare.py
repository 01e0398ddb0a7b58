"""`slass compare`: common random numbers, resumability, backends, errors, the RMSE rule."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from slass_lab.experiments.compare import main as compare_main
from slass_lab.experiments.compare import trial_specs
from slass_lab.experiments.summary import bootstrap_ci, held_curve, rmse_curve
from slass_lab.experiments.trials import TIMING_COLUMNS, TrialSpec, run_trial, trial_seed

SMALL = ["--policies", "flocking,random", "--robots", "1,2", "--trials", "3", "--cycles", "40", "--no-progress"]


def _rows(path: Path, drop=TIMING_COLUMNS) -> list[tuple]:
    with open(path, newline="") as f:
        return [tuple((k, v) for k, v in row.items() if k not in drop) for row in csv.DictReader(f)]


def test_trial_seed_is_the_same_for_every_policy_and_k():
    specs = trial_specs([("mi", 1), ("flocking", 2), ("two-stage", 3)], trials=4, cycles=10, seed=7)
    by_trial = {}
    for s in specs:
        by_trial.setdefault(s.trial, set()).add(s.seed)
    assert all(len(seeds) == 1 for seeds in by_trial.values())
    assert len({next(iter(v)) for v in by_trial.values()}) == 4  # different trials, different seeds
    assert trial_seed(7, 0) != trial_seed(8, 0)


def test_common_random_numbers_same_first_measurement_noise_across_policies():
    # the world's measurement stream is the policy-independent one: same start, same first ranges
    a = run_trial(TrialSpec("flocking", 2, 0, trial_seed(0, 0), 5))["rows"]
    b = run_trial(TrialSpec("random", 2, 0, trial_seed(0, 0), 5))["rows"]
    assert a[0]["source_error"] == b[0]["source_error"]  # identical belief after the identical first cycle
    assert a[1]["x_0"] != b[1]["x_0"]  # the policies then differ


def test_outputs_and_worker_count_do_not_change_results(tmp_path):
    assert compare_main(SMALL + ["--out", str(tmp_path / "w1"), "--workers", "1"]) == 0
    assert compare_main(SMALL + ["--out", str(tmp_path / "w2"), "--workers", "2"]) == 0
    for name in (
        "results.csv",
        "summary.json",
        "summary.md",
        "fig1_trajectories.png",
        "fig2a_rmse_vs_K.png",
        "fig2b_rmse_vs_policy.png",
        "fig2c_distance_vs_K.png",
        "fig2d_distance_vs_policy.png",
    ):
        assert (tmp_path / "w1" / name).stat().st_size > 0
    assert _rows(tmp_path / "w1" / "results.csv") == _rows(tmp_path / "w2" / "results.csv")
    rows = _rows(tmp_path / "w1" / "results.csv")
    assert len({dict(r)["trial"] for r in rows}) == 3
    summary = json.loads((tmp_path / "w1" / "summary.json").read_text())
    cells = {(c["policy"], c["robots"]): c for c in summary["cells"]}
    assert set(cells) == {("flocking", 1), ("flocking", 2), ("random", 1), ("random", 2)}
    for c in cells.values():
        s = c["stats"]
        assert s["trials"] == 3
        lo, hi = s["final_rmse_ci"]
        assert lo <= s["final_rmse_m"] <= hi


def test_resume_after_losing_trials_gives_identical_results(tmp_path):
    out = tmp_path / "r"
    assert compare_main(SMALL + ["--out", str(out), "--workers", "1"]) == 0
    before = _rows(out / "results.csv")
    files = sorted((out / "trials").glob("*.csv"))
    for f in files[::2]:
        f.unlink()
    (out / "results.csv").unlink()
    mtimes = {f: f.stat().st_mtime_ns for f in files[1::2]}
    assert compare_main(SMALL + ["--out", str(out), "--workers", "1"]) == 0
    assert _rows(out / "results.csv") == before
    assert all(f.stat().st_mtime_ns == m for f, m in mtimes.items())  # finished trials were not redone


def test_sigkill_mid_run_then_resume_equals_uninterrupted(tmp_path):
    args = [
        "--policies",
        "flocking",
        "--robots",
        "2",
        "--trials",
        "6",
        "--cycles",
        "150",
        "--no-progress",
        "--workers",
        "1",
    ]
    ref = tmp_path / "ref"
    assert compare_main(args + ["--out", str(ref)]) == 0
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "slass_lab.cli", "compare", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 60
    while time.time() < deadline and len(list((out / "trials").glob("*.csv"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = list((out / "trials").glob("*.csv"))
    assert 2 <= len(done) < 6, "the kill should land mid-sweep"
    assert not list((out / "trials").glob("*.csv.*"))  # no half-written trial file under a final name
    assert compare_main(args + ["--out", str(out)]) == 0
    assert _rows(out / "results.csv") == _rows(ref / "results.csv")


def test_a_failing_trial_is_recorded_shown_and_retried_on_resume(tmp_path, monkeypatch, capsys):
    import policies

    real = policies.run_episode

    def flaky(config, policy, seed, **kw):
        if seed == trial_seed(0, 1):
            raise RuntimeError("simulated fault in trial 1")
        return real(config, policy, seed, **kw)

    monkeypatch.setattr(policies, "run_episode", flaky)
    out = tmp_path / "e"
    args = ["--policies", "flocking", "--robots", "1", "--trials", "3", "--cycles", "10", "--no-progress"]
    args += ["--workers", "1", "--out", str(out)]
    assert compare_main(args) == 1  # a failed trial makes the command fail
    printed = capsys.readouterr().out
    assert "| flocking | 1 | 2 | 1 |" in printed and "RuntimeError: simulated fault in trial 1" in printed
    assert "RuntimeError: simulated fault in trial 1" in (out / "summary.md").read_text()
    errors = sorted((out / "trials").glob("*.error.json"))
    assert len(errors) == 1
    record = json.loads(errors[0].read_text())
    assert "simulated fault in trial 1" in record["error"] and record["spec"]["trial"] == 1
    summary = json.loads((out / "summary.json").read_text())
    (cell,) = summary["cells"]
    assert cell["stats"]["trials"] == 2 and cell["errors"] == 1
    assert cell["first_error"] == "trial 1: RuntimeError: simulated fault in trial 1"
    assert len(list((out / "trials").glob("*.csv"))) == 2

    monkeypatch.setattr(policies, "run_episode", real)  # the fault is gone: a resume retries the trial
    assert compare_main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["ran"] == 1 and summary["meta"]["retried_failed"] == 1
    assert summary["cells"][0]["stats"]["trials"] == 3 and summary["cells"][0]["errors"] == 0
    assert not list((out / "trials").glob("*.error.json"))


@pytest.mark.parametrize(
    "bad",
    [
        ["--trials", "0"],
        ["--robots", "x"],
        ["--policies", "nope"],
        ["--workers", "-1"],
        ["--backend", "spark"],
        ["--paper", "--quick"],
        ["--policies", "sb3:no_such_model"],
    ],
)
def test_bad_arguments_exit_2_with_usage(bad, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        compare_main(bad + ["--out", str(tmp_path)])
    assert e.value.code == 2
    assert "usage: slass compare" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.usefixtures("one_ray_cluster_at_a_time")
def test_ray_backend_gives_the_same_results(tmp_path):
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'slass[ray]'); CI installs it")
    args = ["--policies", "flocking", "--robots", "1,2", "--trials", "2", "--cycles", "30", "--no-progress"]
    assert compare_main(args + ["--out", str(tmp_path / "p"), "--workers", "1"]) == 0
    assert compare_main(args + ["--out", str(tmp_path / "ray"), "--workers", "2", "--backend", "ray"]) == 0
    assert _rows(tmp_path / "p" / "results.csv") == _rows(tmp_path / "ray" / "results.csv")


def test_held_curve_and_rmse_follow_the_papers_rule():
    # a trial that ended at cycle 2 holds its last error (3.0) to the end
    t1 = [{"cycle": 0, "source_error": 10.0}, {"cycle": 1, "source_error": 4.0}, {"cycle": 2, "source_error": 3.0}]
    t2 = [{"cycle": n, "source_error": float(n)} for n in range(5)]
    assert held_curve(t1, "source_error", 4).tolist() == [10.0, 4.0, 3.0, 3.0, 3.0]
    r = rmse_curve([t1, t2], 4)
    assert r[4] == pytest.approx(np.sqrt((3.0**2 + 4.0**2) / 2))
    assert r[0] == pytest.approx(np.sqrt(50.0))


def test_bootstrap_ci_brackets_the_mean_and_shrinks_with_n():
    rng = np.random.default_rng(0)
    small = rng.normal(5, 1, 20)
    big = rng.normal(5, 1, 500)
    lo_s, hi_s = bootstrap_ci(small, np.mean)
    lo_b, hi_b = bootstrap_ci(big, np.mean)
    assert lo_s < small.mean() < hi_s and lo_b < big.mean() < hi_b
    assert (hi_b - lo_b) < (hi_s - lo_s) / 3
