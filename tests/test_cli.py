"""The ``slass`` command line: bad arguments exit 2 with a usage line naming what is
wrong and change nothing; ``slass run`` end to end and deterministic.

``slass compare``'s sweep behaviour (resume, SIGKILL, backends) and its basic bad
arguments are in ``tests/test_compare.py``; the training scripts in ``tests/test_train.py``.
Here every subcommand's argument errors are checked in one place: ``run``, ``compare`` and
``bench`` in-process through :func:`slass_lab.cli.main.main`, ``train`` in one subprocess (it
imports torch and seeds global generators), and the exit code of real processes through
``python -m slass_lab.cli`` and the installed ``slass`` script.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slass_lab.cli.main import main

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable


def run_main(argv, capsys) -> tuple[int, str, str]:
    """``slass ARGV`` in-process: (exit code, stdout, stderr); argparse's SystemExit caught."""
    try:
        code = main(list(argv))
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    out, err = capsys.readouterr()
    return code, out, err


def tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*")) if path.exists() else []


@pytest.fixture
def corrupt_zip(tmp_path) -> Path:
    p = tmp_path / "corrupt_model.zip"
    p.write_bytes(np.random.default_rng(0).bytes(2048))
    return p


# ============================================================================ slass (top level)
@pytest.mark.parametrize(
    "argv, needle",
    [
        ([], "required"),
        (["nope"], "invalid choice: 'nope'"),
        (["--bogus"], "required|--bogus"),  # argparse reports the missing command first
        (["RUN"], "invalid choice: 'RUN'"),
    ],
)
def test_top_level_bad_arguments_exit_2_with_usage(argv, needle, capsys):
    code, _out, err = run_main(argv, capsys)
    assert code == 2
    assert "usage: slass" in err and re.search(needle, err)


def test_top_level_help_lists_every_command(capsys):
    code, out, _ = run_main(["--help"], capsys)
    assert code == 0
    for cmd in ("run", "compare", "train", "bench"):
        assert cmd in out


# ============================================================================ slass run
RUN_BAD = [  # (argv after "run", what the error line must name)
    (["--robots", "0"], "--robots"),
    (["--robots", "-1"], "--robots"),
    (["--robots", "two"], "--robots"),
    (["--robots", "1.5"], "--robots"),
    (["--seed", "-1"], "--seed"),
    (["--seed", "x"], "--seed"),
    (["--cycles", "0"], "--cycles"),
    (["--cycles", "1e3"], "--cycles"),
    (["--policy", "nope"], "--policy"),
    (["--policy", "MI"], "--policy"),
    (["--policy"], "--policy"),
    (["--bogus"], "--bogus"),
    (["stray"], "stray"),
]


@pytest.mark.parametrize("argv, needle", RUN_BAD, ids=[" ".join(a) for a, _ in RUN_BAD])
def test_run_bad_arguments_exit_2_with_usage_and_write_nothing(argv, needle, tmp_path, capsys):
    out_dir = tmp_path / "out"
    code, _, err = run_main(["run", *argv, "--out", str(out_dir), "--no-progress"], capsys)
    assert code == 2
    assert "usage: slass" in err
    assert needle in err.strip().splitlines()[-1]
    assert not out_dir.exists()


@pytest.mark.parametrize("case", ["sb3_without_model", "sb3_missing_model", "sb3_corrupt_model"])
def test_run_bad_model_arguments_exit_2_with_usage_naming_them(case, tmp_path, corrupt_zip, capsys):
    """Semantic argument errors of ``slass run`` (a model that is missing, absent or
    corrupt) exit 2 naming the argument or the path, with a usage line as argparse's own
    errors, and write nothing."""
    out_dir = tmp_path / "out"
    extra, needle = {
        "sb3_without_model": ([], "--model"),
        "sb3_missing_model": (["--model", str(tmp_path / "no_such.zip")], "no_such.zip"),
        "sb3_corrupt_model": (["--model", str(corrupt_zip)], str(corrupt_zip)),
    }[case]
    code, _, err = run_main(["run", "--policy", "sb3", *extra, "--out", str(out_dir), "--no-progress"], capsys)
    assert code == 2
    assert needle in err
    assert "Traceback" not in err
    assert not out_dir.exists()
    assert "usage: slass run" in err, f"no usage line in {err!r}"


def test_run_help_exits_0(capsys):
    code, out, _ = run_main(["run", "--help"], capsys)
    assert code == 0 and "usage: slass run" in out
    for flag in ("--policy", "--robots", "--seed", "--cycles", "--out", "--model"):
        assert flag in out


@pytest.mark.slow
def test_run_end_to_end_writes_summary_and_figure_deterministically(tmp_path, capsys):
    summaries = []
    for i in range(2):
        out_dir = tmp_path / f"run{i}"
        code, out, err = run_main(
            [
                "run",
                "--policy",
                "flocking",
                "--robots",
                "2",
                "--cycles",
                "6",
                "--seed",
                "3",
                "--out",
                str(out_dir),
                "--no-progress",
            ],
            capsys,
        )
        assert code == 0, err
        assert "flocking, K=2, seed 3" in out
        summary = json.loads((out_dir / "summary.json").read_text())
        assert (out_dir / "trajectory_flocking_K2_seed3.png").stat().st_size > 0
        assert summary["cycles"] == 6 and summary["robots"] == 2 and summary["seed"] == 3
        assert not list(out_dir.glob("*.tmp"))
        summary.pop("mean_decision_ms")
        summaries.append(summary)
    assert summaries[0] == summaries[1]


# ============================================================================ slass compare
COMPARE_BAD = [  # not already in tests/test_compare.py
    (["--cycles", "0"], "--cycles"),
    (["--seed", "-1"], "--seed"),
    (["--trials", "x"], "--trials"),
    (["--robots", "0"], "--robots"),
    (["--robots", ""], "--robots"),
    (["--robots", "1,,x"], "--robots"),
    (["--policies", ""], "--policies"),
    (["--policies", " , "], "--policies"),
    (["--policies", "flocking:extra"], "flocking:extra"),
    (["--policies", "sb3"], "sb3"),
    (["--policies", "mi,nope"], "nope"),
    (["--bogus"], "--bogus"),
]


@pytest.mark.parametrize("argv, needle", COMPARE_BAD, ids=[" ".join(a) or "empty" for a, _ in COMPARE_BAD])
def test_compare_bad_arguments_exit_2_with_usage_and_start_nothing(argv, needle, tmp_path, capsys):
    out_dir = tmp_path / "cmp"
    code, _, err = run_main(["compare", *argv, "--out", str(out_dir), "--no-progress", "--workers", "1"], capsys)
    assert code == 2
    assert "usage: slass compare" in err
    assert needle in err.strip().splitlines()[-1]
    assert tree(out_dir) == []


@pytest.mark.parametrize("which", ["missing", "corrupt"])
def test_compare_bad_model_file_exit_2_naming_the_path(which, tmp_path, corrupt_zip, capsys):
    path = corrupt_zip if which == "corrupt" else tmp_path / "absent_model.zip"
    out_dir = tmp_path / "cmp"
    code, _, err = run_main(
        [
            "compare",
            "--policies",
            f"sb3:{path}",
            "--robots",
            "2",
            "--trials",
            "1",
            "--out",
            str(out_dir),
            "--no-progress",
            "--workers",
            "1",
        ],
        capsys,
    )
    assert code == 2
    assert "usage: slass compare" in err and path.name in err
    assert tree(out_dir) == []


# ============================================================================ slass bench
@pytest.mark.parametrize(
    "argv, needle", [(["--bogus"], "--bogus"), (["--quick", "extra"], "extra"), (["--quick=yes"], "--quick")]
)
def test_bench_bad_arguments_exit_2_with_usage(argv, needle, capsys):
    code, _, err = run_main(["bench", *argv], capsys)
    assert code == 2
    assert "usage: slass" in err and needle in err


def test_bench_help_exits_0(capsys):
    code, out, _ = run_main(["bench", "--help"], capsys)
    assert code == 0 and "usage: slass bench" in out and "--quick" in out


# ============================================================================ slass train
#: Flags that keep a wrongly accepted training run to a few seconds.
TRAIN_TINY = [
    "--num-robot-particles",
    "5",
    "--num-source-particles",
    "5",
    "--eval-freq",
    "0",
    "--n-eval-episodes",
    "1",
    "--n-eval-random-source",
    "0",
    "--eval-num-robot-particles",
    "5",
    "--eval-num-source-particles",
    "5",
    "--checkpoint-freq",
    "0",
    "--no-progress",
    "--max-cycles",
    "20",
]

TRAIN_CASES = {  # name: (argv after "train", what the error must name, a regex)
    "no_algorithm": ([], "algorithm"),
    "unknown_algorithm": (["dqn"], "dqn"),
    "unknown_flag": (["ppo", "--bogus"], "--bogus"),
    "not_an_int": (["ppo", "--total-timesteps", "many"], "--total-timesteps"),
    "bad_choice": (["ppo", "--activation", "sigmoid"], "--activation"),
    "bad_choice_sac": (["sac", "--ship-model", "worst"], "--ship-model"),
    "bad_num_robots": (["ppo", "--num-robots", "0"], "num.robots"),
    "bad_particles": (["ppo-shared", "--num-robot-particles", "0"], "num.robot.particles"),
    "zero_timesteps": (["ppo", "--total-timesteps", "0"], "total.timesteps"),
    "negative_timesteps": (["sac", "--total-timesteps", "-5"], "total.timesteps"),
    "zero_envs": (["ppo", "--num-envs", "0"], "num.envs"),
    "zero_batch": (["ppo", "--batch-size", "0"], "batch.size"),
    "zero_n_steps": (["ppo", "--n-steps", "0"], "n.steps"),
    "nan_learning_rate": (["ppo", "--learning-rate", "nan"], "learning.rate"),
    "gamma_above_one": (["ppo", "--gamma", "2.5"], "gamma"),
}

#: Flags that keep a wrongly accepted training run to a few seconds; they come before the
#: case's own flags, which win.
TRAIN_TINY = [
    "--total-timesteps",
    "64",
    "--batch-size",
    "32",
    "--num-robot-particles",
    "5",
    "--num-source-particles",
    "5",
    "--eval-freq",
    "0",
    "--n-eval-episodes",
    "1",
    "--n-eval-random-source",
    "0",
    "--eval-num-robot-particles",
    "5",
    "--eval-num-source-particles",
    "5",
    "--checkpoint-freq",
    "0",
    "--no-progress",
    "--max-cycles",
    "20",
]


def train_argv(name: str, out_dir: str) -> list[str]:
    argv = TRAIN_CASES[name][0]
    if len(argv) < 2:  # no algorithm / unknown algorithm: as typed
        return argv
    algo, flags = argv[0], argv[1:]
    tiny = TRAIN_TINY + (["--n-steps", "32"] if algo.startswith("ppo") else [])
    return [algo, "--out", out_dir, *tiny, *flags]


_TRAIN_DRIVER = r"""
import contextlib, io, json, sys
from pathlib import Path
from slass_lab.cli.main import main
cases = json.loads(sys.argv[1])
results = {}
for name, (argv, out_dir) in cases.items():
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(["train", *argv])
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        except BaseException as e:
            code = f"raised {type(e).__name__}: {e}"
    p = Path(out_dir)
    results[name] = {"code": code, "stderr": err.getvalue()[-4000:],
                     "written": sorted(str(q.relative_to(p)) for q in p.rglob("*")) if p.exists() else []}
print("RESULTS=" + json.dumps(results))
"""


@pytest.fixture(scope="module")
def train_results(tmp_path_factory):
    """Every case of :data:`TRAIN_CASES` in one fresh interpreter (torch is imported once)."""
    base = tmp_path_factory.mktemp("train")
    cases = {name: (train_argv(name, str(base / name)), str(base / name)) for name in TRAIN_CASES}
    proc = subprocess.run(
        [PY, "-c", _TRAIN_DRIVER, json.dumps(cases)],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
        cwd=str(base),
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULTS=")]
    assert proc.returncode == 0 and lines, proc.stderr[-3000:]
    return json.loads(lines[-1][len("RESULTS=") :]), base


def test_rejected_train_commands_write_nothing_outside_their_out_folder(train_results):
    _, base = train_results  # the driver ran with cwd = base: a default "runs/" would land here
    assert sorted(p.name for p in base.iterdir() if p.name not in TRAIN_CASES) == []


@pytest.mark.parametrize("name", sorted(TRAIN_CASES))
def test_train_bad_arguments_exit_2_naming_them_with_usage_and_write_nothing(train_results, name):
    results, base = train_results
    r = results[name]
    _, needle = TRAIN_CASES[name]
    assert r["code"] == 2, f"exit {r['code']!r}; stderr: {r['stderr'][-800:]}"
    assert "Traceback" not in r["stderr"], r["stderr"][-800:]
    assert re.search(needle, r["stderr"]), r["stderr"][-800:]
    assert r["written"] == [], f"a rejected command wrote {r['written']}"
    assert not (base / name).exists() or tree(base / name) == []
    assert "usage: slass train" in r["stderr"], f"no usage line in {r['stderr'][-800:]!r}"


def test_train_help_exits_0(capsys):
    code, out, _ = run_main(["train", "--help"], capsys)
    assert code == 0 and "usage: slass train" in out
    for algo in ("ppo", "sac", "ppo-shared", "dagger"):
        assert algo in out


# ============================================================================ real processes
@pytest.mark.parametrize(
    "argv",
    [["run", "--robots", "0"], ["compare", "--trials", "0"], ["bench", "--bogus"], ["train", "nope"], ["nope"]],
    ids=lambda a: " ".join(a),
)
def test_exit_code_2_in_a_real_process(argv, tmp_path):
    proc = subprocess.run(
        [PY, "-m", "slass_lab.cli", *argv, *(["--out", str(tmp_path / "o")] if argv[0] in ("run", "compare") else [])],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        cwd=str(tmp_path),
    )
    assert proc.returncode == 2, proc.stderr
    assert "usage:" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_installed_slass_script_exit_codes(tmp_path):
    script = Path(PY).with_name("slass")
    if not script.exists():
        pytest.fail(f"the console script {script} is not installed (pip install -e .)")
    bad = subprocess.run(
        [str(script), "run", "--seed", "-3"],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        cwd=str(tmp_path),
    )
    assert bad.returncode == 2 and "usage: slass run" in bad.stderr and "--seed" in bad.stderr
    ok = subprocess.run(
        [str(script), "--help"], capture_output=True, text=True, check=False, timeout=120, cwd=str(tmp_path)
    )
    assert ok.returncode == 0 and "compare" in ok.stdout


def test_an_interrupted_run_leaves_no_folder_it_made(tmp_path, monkeypatch):
    import policies

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(policies, "run_episode", interrupted)
    kept = tmp_path / "kept"
    kept.mkdir()
    with pytest.raises(KeyboardInterrupt):
        main(["run", "--robots", "1", "--out", str(kept / "new" / "deeper"), "--no-progress"])
    assert kept.is_dir() and not (kept / "new").exists()  # the folders it made are gone, the one before stays
