"""`slass compare` reliability, files and arguments: trial identity (a model's content, not
its path), validation of every trial file on resume, a deduplicated grid, configuration
errors refused before any trial, contradicting options refused, and ``--source``.

Process faults (a second sweep, disk full, killed workers and sweeps) are in
``tests/test_compare_faults.py``; failed trials in ``tests/test_compare.py``.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from compare_helpers import run
from helpers import ARCHIVE, archived

from slass_lab.experiments.compare import build_parser, resolve
from slass_lab.experiments.grid import trial_sources
from slass_lab.experiments.trials import TIMING_COLUMNS, TrialSpec, trial_seed

MODELS = ARCHIVE
FAST = ["--no-progress", "--workers", "1"]


def rows(path: Path, drop=TIMING_COLUMNS) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*")) if path.exists() else []


def copy_model(name: str, dest: Path) -> Path:
    """A shipped model and its metadata copied to ``dest`` (a .pt path)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(MODELS / f"{name}.pt", dest)
    shutil.copyfile(MODELS / f"{name}.json", dest.with_suffix(".json"))
    return dest


# ------------------------------------------------------------------ 1. identity
def test_every_part_of_a_trial_changes_its_identity():
    base = TrialSpec("flocking", 2, 0, 11, 30)
    variants = [
        TrialSpec("random", 2, 0, 11, 30),
        TrialSpec("flocking", 3, 0, 11, 30),
        TrialSpec("flocking", 2, 1, 11, 30),
        TrialSpec("flocking", 2, 0, 12, 30),
        TrialSpec("flocking", 2, 0, 11, 31),
        TrialSpec("flocking", 2, 0, 11, 30, source=(120.0, 30.0)),
        TrialSpec("flocking", 2, 0, 11, 30, policy_id='{"describe": {"separation_margin": 1.0}}'),
    ]
    ids = {base.trial_id} | {v.trial_id for v in variants}
    assert len(ids) == len(variants) + 1
    assert TrialSpec("flocking", 2, 0, 11, 30).key == base.key  # and stable
    # spec strings that the old file names confused
    assert TrialSpec("sb3:a/b.zip", 2, 0, 1, 5).key != TrialSpec("sb3:a_b.zip", 2, 0, 1, 5).key
    assert TrialSpec("sb3:x:y", 2, 0, 1, 5).key != TrialSpec("sb3:x-y", 2, 0, 1, 5).key


def test_model_paths_never_share_trial_files_and_a_replaced_model_is_rerun(tmp_path, capsys):
    paths = [
        copy_model("ppo_K2", tmp_path / "a" / "b.pt"),
        copy_model("ppo_K2", tmp_path / "a_b.pt"),
        copy_model("ppo_K2", tmp_path / "x:y.pt"),
        copy_model("ppo_K2", tmp_path / "x-y.pt"),
    ]
    out = tmp_path / "out"
    argv = ["--policies", ",".join(f"sb3:{p}" for p in paths), "--robots", "2", "--trials", "1", "--cycles", "5"]
    argv += FAST + ["--out", str(out)]
    code, _, err = run(argv, capsys)
    assert code == 0, err
    first = {p.name for p in (out / "trials").glob("*.csv")}
    assert len(first) == 4  # one file per model path
    summary = json.loads((out / "summary.json").read_text())
    assert [c["stats"]["trials"] for c in summary["cells"]] == [1, 1, 1, 1]

    copy_model("sac_K2", paths[0])  # another model under the same path
    code, _, err = run(argv, capsys)
    assert code == 0, err
    meta = json.loads((out / "summary.json").read_text())["meta"]
    assert (meta["ran"], meta["skipped"]) == (1, 3)  # the replaced model's trial ran again, the others did not
    second = {p.name for p in (out / "trials").glob("*.csv")}
    assert len(second - first) == 1
    used = {r["trial_id"] for r in rows(out / "results.csv") if r["policy"] == f"sb3:{paths[0]}"}
    assert used and not any(name.endswith(f"{tid}.csv") for tid in used for name in first)


def test_a_model_replaced_after_planning_fails_its_trial_instead_of_running_the_new_one(tmp_path):
    from slass_lab.experiments.grid import trial_specs
    from slass_lab.experiments.trials import run_trial

    path = copy_model("ppo_K2", tmp_path / "m.pt")
    (spec,) = trial_specs([(f"sb3:{path}", 2)], trials=1, cycles=5, seed=0)
    copy_model("sac_K2", path)  # replaced between the plan and the trial
    result = run_trial(spec)
    assert "changed after the sweep was planned" in result["error"]


# ------------------------------------------------------------------ 2. validation on resume
def _corruptions(files: list[Path]) -> dict[Path, str]:
    """Six real faults, one per trial file; returns what each should be rejected for."""
    garbage, mid_row, empty, line_cut, foreign, relabeled = files
    garbage.write_bytes(np.random.default_rng(0).bytes(3000))
    text = mid_row.read_bytes()
    mid_row.write_bytes(text[: text.rindex(b"\n", 0, len(text) - 1) + 25])
    empty.write_bytes(b"")
    lines = line_cut.read_text().splitlines(keepends=True)
    line_cut.write_text("".join(lines[:-3]))
    foreign.write_bytes(relabeled.read_bytes())  # another trial's rows under this trial's name
    relabeled.write_text(relabeled.read_text().replace("\nflocking,", "\nrandom,", 1))
    return {
        garbage: "not UTF-8",
        mid_row: "cut mid-row",
        empty: "empty file",
        line_cut: "truncated",
        foreign: "another trial",
        relabeled: "another trial: policy",
    }


def test_resume_rejects_every_bad_trial_file_by_path_and_reruns_it(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--policies", "flocking", "--robots", "1,2", "--trials", "3", "--cycles", "20", *FAST, "--out", str(out)]
    assert run(argv, capsys)[0] == 0
    reference = rows(out / "results.csv")
    files = sorted((out / "trials").glob("*.csv"))
    expected = _corruptions(files)
    code, _, err = run(argv, capsys)
    assert code == 0
    assert "Traceback" not in err
    for path, reason in expected.items():
        (line,) = [ln for ln in err.splitlines() if str(path) in ln]
        assert "rejected" in line and reason in line, line
    assert len(list((out / "trials" / "rejected").iterdir())) == 6
    assert json.loads((out / "summary.json").read_text())["meta"]["ran"] == 6
    assert rows(out / "results.csv") == reference  # rerun, not used


# ------------------------------------------------------------------ 3. repeated values
def test_repeated_policies_and_robots_count_each_trial_once(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--policies", "flocking,random,flocking", "--robots", "2,1,2,02", "--trials", "2", "--cycles", "5"]
    code, _, err = run(argv + FAST + ["--out", str(out)], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert sorted((c["policy"], c["robots"], c["stats"]["trials"]) for c in summary["cells"]) == [
        ("flocking", 1, 2),
        ("flocking", 2, 2),
        ("random", 1, 2),
        ("random", 2, 2),
    ]
    assert summary["meta"]["ran"] == 8
    finished = [(r["policy"], r["robots"], r["trial"]) for r in rows(out / "results.csv") if r["done"] == "1"]
    assert len(finished) == len(set(finished)) == 8


# ------------------------------------------------------------------ 5. configuration errors
@pytest.fixture
def read_only_dir(tmp_path):
    """A real read-only file system (a tmpfs mounted ro); skipped where mounting is not allowed."""
    d = tmp_path / "ro"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True)
    if r.returncode:
        pytest.skip(f"cannot mount a read-only tmpfs here: {r.stderr.decode().strip()}")
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


def _bad_model(tmp_path: Path, which: str) -> Path:
    if which == "truncated":
        data = (MODELS / "ppo_K2.pt").read_bytes()
        path = tmp_path / "truncated.pt"
        path.write_bytes(data[: len(data) // 2])
    elif which == "garbage":
        path = tmp_path / "garbage.zip"
        path.write_bytes(np.random.default_rng(1).bytes(4096))
    else:
        path = tmp_path / "absent.zip"
    return path


@pytest.mark.parametrize("which", ["truncated", "garbage", "absent"])
def test_missing_or_unreadable_model_is_refused_before_any_trial(which, tmp_path, capsys):
    path = _bad_model(tmp_path, which)
    out = tmp_path / "out"
    argv = ["--policies", f"flocking,sb3:{path}", "--robots", "2", "--trials", "1", "--cycles", "5"]
    code, _, err = run(argv + FAST + ["--out", str(out)], capsys)
    assert code == 2 and "usage: slass compare" in err and path.name in err.splitlines()[-1]
    assert tree(out) == []


def test_an_agent_trained_for_another_k_is_refused_before_any_trial(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--policies", f"flocking,sb3:{archived('ppo_K2')}", "--robots", "2,3", "--trials", "1", "--cycles", "5"]
    code, _, err = run(argv + FAST + ["--out", str(out)], capsys)
    assert code == 2 and "usage: slass compare" in err
    assert "does not fit this episode's K = 3" in err.splitlines()[-1]
    assert tree(out) == []


@pytest.mark.parametrize("where", ["file", "under_a_file", "read_only"])
def test_an_unusable_out_is_refused_before_any_trial(where, tmp_path, capsys, request):
    if where == "read_only":
        out, needle = request.getfixturevalue("read_only_dir") / "out", "Read-only file system"
    else:
        (tmp_path / "f").write_text("a file\n")
        out, needle = (tmp_path / "f", "is a file") if where == "file" else (tmp_path / "f" / "out", "cannot write")
    code, _, err = run(["--policies", "flocking", "--robots", "1", "--trials", "1", *FAST, "--out", str(out)], capsys)
    assert code == 2 and "usage: slass compare" in err
    last = err.splitlines()[-1]
    assert "--out" in last and needle in last
    if where != "read_only":  # the file in the way is left as it was
        assert (tmp_path / "f").read_text() == "a file\n"


# ------------------------------------------------------------------ 8. contradicting options
@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--paper", "--trials", "3"], "--paper"),
        (["--paper", "--cycles", "50"], "--cycles"),
        (["--paper", "--policies", "mi"], "--policies"),
        (["--paper", "--source", "random"], "--source"),
        (["--quick", "--robots", "2"], "--quick"),
        (["--quick", "--policies", "mi"], "--quick"),
        (["--address", "127.0.0.1:6379"], "--backend ray"),
        (["--source", "500,500"], "outside area"),
        (["--source", "1,1"], "stop_radius"),
    ],
)
def test_contradicting_options_exit_2_and_run_nothing(argv, needle, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run(argv + FAST + ["--out", str(out)], capsys)
    assert code == 2 and "usage: slass compare" in err and needle in err.splitlines()[-1]
    assert tree(out) == []


def test_explicit_trials_and_cycles_win_over_quick():
    def plan(*argv):
        p = resolve(build_parser().parse_args(list(argv)))
        return p.trials, p.cycles, len(p.cells)

    assert plan("--quick") == (5, 500, 5)
    assert plan("--quick", "--trials", "2", "--cycles", "7") == (2, 7, 5)
    assert plan("--paper") == (100, 500, 5)
    assert plan("--policies", "mi", "--robots", "1,2") == (100, 500, 2)


# ------------------------------------------------------------------ scenarios: --source
def _sources_by_trial(path: Path) -> dict[int, set]:
    out: dict = {}
    for r in rows(path):
        out.setdefault(int(r["trial"]), set()).add((float(r["source_x"]), float(r["source_y"])))
    return out


def test_random_source_is_the_same_for_every_policy_and_k(tmp_path, capsys):
    from slass_env.model.scenario import default_starts

    out = tmp_path / "out"
    argv = ["--policies", "flocking,random", "--robots", "1,2", "--trials", "3", "--cycles", "5", "--source", "random"]
    code, _, err = run(argv + FAST + ["--out", str(out), "--seed", "4"], capsys)
    assert code == 0, err
    by_trial = _sources_by_trial(out / "results.csv")
    assert all(len(s) == 1 for s in by_trial.values())  # one source per trial, under every policy and K
    sources = [next(iter(by_trial[i])) for i in range(3)]
    assert len(set(sources)) == 3
    assert sources == trial_sources("random", 4, 3, [1, 2], 5)  # resolved from (base seed, trial) alone
    starts = np.array(default_starts(2))
    for x, y in sources:
        assert 0 <= x <= 150 and 0 <= y <= 150
        assert np.hypot(*(starts - (x, y)).T).min() >= 20.0
    assert "random source per trial" in (out / "summary.md").read_text()
    assert trial_sources("random", 5, 3, [1, 2], 5) != sources


def test_fixed_source_and_the_default_papers_source(tmp_path, capsys):
    from policies import make, run_episode
    from slass_env import SLASSConfig

    fixed, paper = tmp_path / "fixed", tmp_path / "paper"
    argv = ["--policies", "flocking", "--robots", "2", "--trials", "2", "--cycles", "20", *FAST]
    assert run(argv + ["--out", str(fixed), "--source", "120,30"], capsys)[0] == 0
    assert set().union(*_sources_by_trial(fixed / "results.csv").values()) == {(120.0, 30.0)}
    assert "fixed source (120, 30)" in (fixed / "summary.md").read_text()

    assert run(argv + ["--out", str(paper)], capsys)[0] == 0  # the default: the paper's source and configs
    assert set().union(*_sources_by_trial(paper / "results.csv").values()) == {(100.0, 100.0)}
    assert "the paper's fixed source (100, 100)" in (paper / "summary.md").read_text()
    got = [r for r in rows(paper / "results.csv") if r["trial"] == "1"]
    rec = run_episode(SLASSConfig.paper(2, max_cycles=20), make("flocking"), trial_seed(0, 1))
    assert [float(r["source_error"]) for r in got] == [float(e) for e in rec.source_error]


def test_trial_ids_stay_those_recorded_before_later_config_fields():
    """A config field added since identity version 1 (reward_estimate) leaves the trial names
    alone at its default: these ids are the ones the trials had before the field existed."""
    from slass_lab.experiments.identity import config_identity
    from slass_lab.experiments.trials import TrialSpec

    assert TrialSpec(policy="mi", robots=2, trial=3, seed=12345, max_cycles=500).trial_id == "61df37d55aef0654"
    spec = TrialSpec(policy="mi", robots=1, trial=0, seed=1, max_cycles=200, source=(30.0, 40.0))
    assert spec.trial_id == "3c2a9878d9c90079"
    assert "reward_estimate" not in spec.identity["config"]
    assert config_identity({"reward_estimate": 2.0, "d_min": 4.0}) == {"reward_estimate": 2.0, "d_min": 4.0}
