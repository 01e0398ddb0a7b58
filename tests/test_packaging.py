"""The command and the wheel: ``slass --version``, ``slass bench --quick`` (and the compile
timings it leaves out), and a built wheel that carries the benchmarks, the command and the
shipped agents (so ``slass bench`` runs from an installed wheel, not only from a clone)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from slass_env import __version__
from slass_lab.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"slass {__version__}"


def test_version_is_written_once():
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in pyproject and __version__ not in pyproject


@pytest.mark.slow
def test_bench_quick_runs_every_benchmark():
    res = subprocess.run(
        [sys.executable, "-m", "slass_lab.cli", "bench", "--quick"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd="/",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    for marker in ("steps/s", "Monte Carlo options", "ratio", "MI / learned", "batched", "| before, this code |"):
        assert marker in res.stdout, marker
    # --quick leaves out the fresh-process compile timings (test below), and says so
    assert "compile timings are left out" in res.stdout
    assert "cold cache" not in res.stdout and "First MI decision" not in res.stdout


@pytest.mark.slow
def test_the_fresh_process_compile_timings_run():
    """The two measurements ``slass bench`` makes without ``--quick``, here from numba's
    cache (an empty one compiles every kernel: ~20 s each): a fresh process's first MI
    decision, and its first steps of both beliefs."""
    from slass_lab.benchmarks import bench_decision, bench_vector

    assert 0.0 < bench_decision.first_decision_seconds(empty_cache=False) < 60.0
    res = subprocess.run([sys.executable, "-c", bench_vector._FIRST_CALL], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert 0.0 < float(res.stdout.split()[-1]) < 120.0


@pytest.mark.slow
def test_wheel_carries_benchmarks_command_agents_and_type_markers(tmp_path):
    build_dir_existed = (ROOT / "build").exists()
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if not build_dir_existed:  # setuptools builds in the source tree: leave it as it was
        shutil.rmtree(ROOT / "build", ignore_errors=True)
    assert res.returncode == 0, res.stderr[-3000:]
    (wheel,) = tmp_path.glob("slass-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in (
        "slass_lab/benchmarks/bench_filter.py",
        "slass_lab/benchmarks/bench_mi.py",
        "slass_lab/cli/main.py",
        "slass_env/belief/reference.py",
        "slass_env/py.typed",
        "policies/py.typed",
    ):
        assert needed in names, needed
    assert any(n.startswith("policies/learned/models/") for n in names)
    assert not any(n.startswith("tests/") for n in names)
    top_level = {n.split("/")[0] for n in names if not n.startswith("slass-")}  # less the .dist-info
    assert top_level == {"slass_env", "policies", "train", "slass_lab"}


def test_no_merge_conflict_markers_are_left_in_the_sources():
    """A merge once committed its conflict markers inside SLASSEnv's docstring."""
    paths = [*ROOT.glob("*.md")]
    for sub in ("slass_env", "policies", "train", "slass_lab", "docs", "tests", "examples"):
        paths += [p for p in (ROOT / sub).rglob("*") if p.suffix in (".py", ".md") and p.is_file()]
    bad = [
        f"{path.relative_to(ROOT)}:{n}"
        for path in sorted(paths)
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if line.lstrip().startswith(("<<<<<<< ", ">>>>>>> "))
    ]
    assert not bad, bad


def test_the_training_benchmark_takes_release_0_1_from_the_history(tmp_path):
    """``bench_training``'s "before" run is release 0.1's own code, out of this clone's history."""
    from slass_lab.benchmarks import bench_training

    try:
        known = subprocess.run(
            ["git", "-C", str(ROOT), "cat-file", "-e", f"{bench_training.RELEASE_0_1}^{{commit}}"], capture_output=True
        )
    except FileNotFoundError:
        pytest.skip("git is not installed")
    if known.returncode != 0:
        pytest.skip("this clone has no history of release 0.1 (a shallow clone)")
    code = bench_training.release_code(tmp_path)
    assert code is not None and (code / "train" / "ppo_central.py").is_file()
    assert '__version__ = "0.1.0"' in (code / "slass_env" / "__init__.py").read_text()


def test_the_training_benchmark_skips_release_0_1_without_a_history(tmp_path, monkeypatch):
    from slass_lab.benchmarks import bench_training

    monkeypatch.setattr(bench_training, "ROOT", tmp_path / "no_repo")
    (tmp_path / "no_repo").mkdir()
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    assert bench_training.release_code(tmp_path) is None


def test_a_failing_training_run_is_reported_and_the_other_routes_still_run(monkeypatch, capsys):
    from slass_lab.benchmarks import bench_training

    with pytest.raises(bench_training.RunFailed, match="exit 2"):  # a real run that fails (a bad flag)
        bench_training.learn_steps_per_second(ROOT, ["--num-robots", "0"], 10)

    def fake(code, flags, steps, timeout=0.0):
        if flags == bench_training.BEFORE_FLAGS:
            raise bench_training.RunFailed("exit 1: boom")
        return 1000.0

    monkeypatch.setattr(bench_training, "learn_steps_per_second", fake)
    assert bench_training.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert "| after | 1,000 | - |" in out and "| before, this code | failed: exit 1: boom | - |" in out


def test_the_vector_benchmarks_peak_rss_is_its_own_process_not_its_parent(monkeypatch):
    """The child's peak is read from its own VmHWM: ``ru_maxrss`` would report the pages of a
    big parent at the fork (here 600 MB more)."""
    import numpy as np

    from slass_lab.benchmarks import bench_vector

    if not Path("/proc/self/status").exists():
        pytest.skip("no /proc: the benchmark falls back to ru_maxrss")
    ballast = np.ones(75_000_000)  # 600 MB, touched
    _, rss = bench_vector.memory(n=1, k=2, particles=10)
    assert ballast[-1] == 1.0 and 0 < rss < 500


@pytest.mark.parametrize(
    "module, argv",
    [
        ("slass_lab.benchmarks.bench_learned", ["--cycles", "0"]),
        ("slass_lab.benchmarks.bench_learned", ["--repeats", "0"]),
        ("slass_lab.benchmarks.bench_vector", ["--steps", "-1"]),
        ("slass_lab.benchmarks.bench_training", ["--repeats", "0"]),
    ],
)
def test_a_bad_benchmark_flag_is_a_usage_error(module, argv, capsys):
    import importlib

    with pytest.raises(SystemExit) as e:
        importlib.import_module(module).main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "usage:" in err and argv[0] in err
