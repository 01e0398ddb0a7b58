"""``slass study NAME``: every study on compare's machinery. Each study's table on a tiny grid
equals the table the study's old runner (its own pool and JSONL log, before the studies
moved onto compare's runner) wrote on the same grid (``tests/data/studies/``, timing columns
aside); a study runs, writes its table, JSON and figure, resumes from its trial files,
reruns a torn trial file, keeps other seeds' and cycle counts' trials apart, and refuses
bad input with exit 2 having written nothing."""

from __future__ import annotations

import csv
import io
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from slass_lab.experiments.lock import SweepLock
from slass_lab.experiments.storage import TrialStore
from slass_lab.experiments.studies import STUDIES
from slass_lab.experiments.studies.base import in_trial_order
from slass_lab.experiments.studies.runner import main
from slass_lab.experiments.trials import TIMING_COLUMNS

GOLDEN = Path(__file__).parent / "data" / "studies"

#: study -> (golden file, arguments the old runner was given for it, columns that are timings)
GOLDEN_RUNS = {
    "two-stage-budget": ("two_stage_budget.md", ["--trials", "2", "--cycles", "60"], ()),
    "nlos": ("nlos.md", ["--trials", "2", "--probabilities", "0,0.2", "--likelihoods", "gaussian,robust"], ()),
    "recovery": ("recovery.md", ["--trials", "1", "--policies", "mi,flocking"], ()),
    "recovery-random": (
        "recovery_random.md",
        ["--robots", "1", "--trials", "2", "--policies", "random", "--source", "random"],
        (),
    ),
    "team-size": ("team_size.md", ["--robots", "1,2", "--trials", "1"], ("decision (ms)",)),
    "decentralised": ("decentralised.md", ["--robots", "2", "--trials", "1"], ("decision / robot (ms)",)),
}


def without(md: str, columns: tuple[str, ...]) -> list[list[str]]:
    """The table's lines split into cells, the named columns blanked (machine timings)."""
    lines = [line.split("|") for line in md.splitlines()]
    header = next((cells for cells in lines if any(c.strip() in columns for c in cells)), None)
    drop = {i for i, c in enumerate(header or []) if c.strip() in columns}
    return [[("*" if i in drop and len(cells) == len(header) else c) for i, c in enumerate(cells)] for cells in lines]


@pytest.mark.slow
@pytest.mark.parametrize("case", list(GOLDEN_RUNS))
def test_a_studys_table_equals_the_old_runners_on_the_same_grid(case, tmp_path):
    name, argv, timings = GOLDEN_RUNS[case]
    study = case.removesuffix("-random")
    assert main([study, *argv, "--out", str(tmp_path), "--no-progress"]) == 0
    new = (tmp_path / "table.md").read_text()
    old = (GOLDEN / name).read_text()
    assert without(new, timings) == without(old, timings)
    if timings:  # the timing columns hold numbers all the same
        assert re.search(r"\| \d+\.\d \|", new)


def test_the_list_names_every_study_and_a_missing_or_unknown_name_is_a_usage_error(capsys):
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in STUDIES)
    for argv in ([], ["nope"], ["--list", "nlos"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and "usage:" in capsys.readouterr().err


def test_slass_study_is_the_command(capsys):
    from slass_lab.cli.main import main as slass

    assert slass(["study", "--list"]) == 0 and "team-size" in capsys.readouterr().out


def test_a_cells_statistics_do_not_depend_on_the_order_the_trials_finished_in():
    """Trial files are read back in any order; the CI resamples records by index, so the
    runner puts them in trial order first (:func:`.base.in_trial_order`)."""
    from slass_lab.experiments.studies.nlos import table

    rng = np.random.default_rng(0)
    rows = [{"trial": i, "p": 0.1, "likelihood": "gaussian", "success": bool(rng.random() < 0.8),
             "final_error": float(rng.random()), "cycles": 200} for i in range(50)]  # fmt: skip
    shuffled = [rows[i] for i in rng.permutation(50)]
    cell = [0.1], ["gaussian"]
    assert table(in_trial_order(shuffled), *cell) == table(rows, *cell)
    # the premise: the order alone moves the CI (some swap of two neighbouring trials changes the table)
    swaps = (rows[:i] + [rows[i + 1], rows[i]] + rows[i + 2 :] for i in range(49))
    assert any(table(swapped, *cell) != table(rows, *cell) for swapped in swaps)


@pytest.mark.parametrize(
    "argv",
    [
        ["nlos", "--trials", "-2"],
        ["nlos", "--robots", "0"],
        ["nlos", "--probabilities", "2"],
        ["nlos", "--likelihoods", "foo"],
        ["recovery", "--trials", "0"],
        ["team-size", "--workers", "0"],
        ["two-stage-budget", "--cycles", "0"],
        ["decentralised", "--workers", "-1"],
        # a value listed twice would count its trials twice (and narrow the CIs): refused
        ["team-size", "--robots", "1,1"],
        ["nlos", "--probabilities", "0,0"],
        ["nlos", "--likelihoods", "robust,robust"],
        ["decentralised", "--robots", "1,1"],
        ["decentralised", "--modes", "central,central"],
        ["decentralised", "--modes", "nope"],
        ["recovery", "--policies", "nope"],
        ["recovery", "--robots", "1", "--policies", "sb3:mi_imitation_K2"],  # an agent of another K
        ["recovery", "--source", "500,500"],
        ["team-size", "--robots", "x"],
        # seeds and sizes out of range, before --out is made
        *[[name, "--seed", "-1"] for name in STUDIES],
        *[[name, "--trials", "1000000000"] for name in STUDIES],
        ["team-size", "--robots", "1000000"],
        ["decentralised", "--robots", "2,1000000"],
        ["nlos", "--robots", "1000000"],
        ["recovery", "--robots", "1000000"],
        ["nlos", "--probabilities", "nan"],
        ["nlos", "--address", "localhost:6379"],  # a Ray address without --backend ray
        ["nlos", "--backend", "dask"],
        ["learned", "--settings", "nope"],
        ["learned", "--runs", "no-such-folder"],
        ["learned", "--robots", "9"],
    ],
)
def test_a_bad_study_flag_is_a_usage_error_that_writes_nothing(argv, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"usage: slass study {argv[0]}" in err and argv[-2] in err  # names the flag
    assert not out.exists()


@pytest.mark.parametrize("name", list(STUDIES))
def test_an_out_that_is_a_file_is_a_usage_error(name, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    with pytest.raises(SystemExit) as e:
        main([name, "--trials", "1", "--out", str(afile)])
    assert e.value.code == 2 and "--out" in capsys.readouterr().err and afile.read_text() == "keep\n"


def test_a_second_sweep_on_the_same_out_is_refused(tmp_path, capsys):
    with SweepLock(tmp_path, "the first sweep"):
        with pytest.raises(SystemExit) as e:
            main(["nlos", "--out", str(tmp_path), "--trials", "1"])
    assert e.value.code == 2 and "another sweep is running" in capsys.readouterr().err
    assert not list((tmp_path / "trials").glob("*.csv"))


def test_a_studys_trials_are_compare_trials_named_by_their_cell_and_measure():
    """A cell's config fields and measure are in the trial's identity; a compare trial's
    identity is as it was (its trial id is pinned in test_compare_reliability)."""
    from slass_lab.experiments.trials import TrialSpec

    base = TrialSpec("mi", 2, 0, 1, 500)
    cell = TrialSpec("mi", 2, 0, 1, 500, fields=(("nlos_probability", 0.1),))
    measured = TrialSpec("mi", 2, 0, 1, 500, fields=(("source_recovery", True),), measure="recoveries")
    default = TrialSpec("mi", 2, 0, 1, 500, preset="default")
    assert "measure" not in base.identity and measured.identity["measure"] == "recoveries"
    assert len({base.trial_id, cell.trial_id, measured.trial_id}) == 3
    assert cell.config.nlos_probability == 0.1 and measured.config.source_recovery
    assert default.config == base.config.replace()  # K <= 3: the paper's preset is the default config
    assert TrialSpec("mi", 2, 0, 1, 500, fields=(("b", 1), ("a", 2))).fields == (("a", 2), ("b", 1))
    for bad, match in (({"preset": "nope"}, "preset"), ({"measure": "nope"}, "measure")):
        with pytest.raises(ValueError, match=match):
            TrialSpec("mi", 2, 0, 1, 500, **bad)
    with pytest.raises(ValueError, match="nlos_probability"):
        _ = TrialSpec("mi", 2, 0, 1, 500, fields=(("nlos_probability", 2.0),)).config


def test_a_study_runs_resumes_and_reruns_a_torn_trial_file(tmp_path, capsys):
    """The NLOS study on one cell: its table, JSON and trial files; run again, nothing runs;
    a trial file cut mid-write is rejected and its trial run again, to the same result."""
    argv = ["nlos", "--trials", "2", "--probabilities", "0.1", "--likelihoods", "robust", "--out", str(tmp_path)]
    argv += ["--no-progress"]
    assert main(argv) == 0
    assert "| 0.1 | robust | 2 |" in (tmp_path / "table.md").read_text()
    doc = json.loads((tmp_path / "table.json").read_text())
    assert doc["study"] == "nlos" and doc["failed_trials"] == 0 and len(doc["records"]) == 2
    assert [r["trial"] for r in doc["records"]] == [0, 1] and doc["records"][0]["likelihood"] == "robust"
    files = sorted((tmp_path / "trials").glob("*.csv"))
    assert len(files) == 2
    capsys.readouterr()
    assert main(argv) == 0
    assert "0 trials run (0 retried after failing), 2 already done" in capsys.readouterr().out
    first = files[0].read_bytes()
    files[0].write_bytes(first[: len(first) // 2])  # killed mid-write
    assert main(argv) == 0
    out = capsys.readouterr()
    assert "1 trials run" in out.out and "1 trial file(s) rejected" in out.out and "rejected" in out.err

    def results(raw: bytes) -> list[dict]:
        rows = list(csv.DictReader(io.StringIO(raw.decode())))
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]

    assert results(files[0].read_bytes()) == results(first)  # seeded: the rerun wrote the same trial


@pytest.mark.slow
def test_team_size_draws_random_sources_and_writes_its_figure(tmp_path, capsys):
    assert main(["team-size", "--robots", "1", "--trials", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    records = json.loads((tmp_path / "table.json").read_text())["records"]
    assert sorted(r["source"] for r in records) == ["paper", "random"] and records[0]["stop_radius"] == 5.0
    assert "| paper | 1 | 5 | 1 |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "team_size.png").stat().st_size > 0


@pytest.mark.slow
def test_decentralised_counts_messages(tmp_path):
    argv = ["decentralised", "--robots", "2", "--modes", "central,radius 30 m", "--trials", "1", "--out", str(tmp_path)]
    assert main([*argv, "--no-progress"]) == 0
    records = {r["mode"]: r for r in json.loads((tmp_path / "table.json").read_text())["records"]}
    assert records["central"]["bytes_per_robot_cycle"] == 0 and "adoptions" not in records["central"]
    assert records["radius 30 m"]["bytes_per_robot_cycle"] == 49  # 35 + 4 (K - 1) + 10
    assert 0.0 <= records["radius 30 m"]["received_per_robot_cycle"] <= 1.0
    assert "| 2 | radius 30 m | 1 |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "decentralised.png").stat().st_size > 0


def test_two_stage_budget_holds_finished_trials_at_their_final_error_and_keeps_cycle_counts_apart(tmp_path):
    from slass_lab.experiments.studies.two_stage_budget import rmse_curve

    curve = rmse_curve([{"source_error": [3.0, 2.0]}, {"source_error": [4.0, 1.0, 0.0]}], 3)
    assert curve.tolist() == pytest.approx([5 / 2**0.5, (5 / 2) ** 0.5, 2 / 2**0.5, 2 / 2**0.5])
    common = ["two-stage-budget", "--out", str(tmp_path), "--trials", "1", "--no-progress"]
    assert main([*common, "--cycles", "3"]) == 0
    records = json.loads((tmp_path / "table.json").read_text())["records"]
    assert len(records) == 4 and all(len(r["source_error"]) == r["cycles"] + 1 for r in records)
    # another cycle count or base seed: trials of their own, beside the first sweep's
    assert main([*common, "--cycles", "4", "--seed", "9"]) == 0
    assert len(list((tmp_path / "trials").glob("*.csv"))) == 8


@pytest.mark.slow
def test_recovery_with_random_sources_runs_compares_trials(tmp_path, capsys):
    """--source random: trial i meets slass compare's source i, and a cell with recovery off
    is slass compare's trial (the same episode); a policy given twice runs once; other base
    seeds are other trials, and the table is this invocation's trials only."""
    from slass_lab.experiments.grid import trial_sources
    from slass_lab.experiments.trials import TrialSpec, run_trial, trial_seed

    argv = ["recovery", "--robots", "1", "--policies", "random", "--trials", "2", "--source", "random"]
    argv += ["--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    records = json.loads((tmp_path / "table.json").read_text())["records"]
    sources = trial_sources("random", 0, 2, [1], 500)
    assert sorted((r["trial"], r["recovery"]) for r in records) == [(0, False), (0, True), (1, False), (1, True)]
    for r in records:
        assert tuple(r["source"]) == sources[r["trial"]] != (100.0, 100.0)
    for r in (r for r in records if not r["recovery"]):
        spec = TrialSpec("random", 1, r["trial"], trial_seed(0, r["trial"]), 500, source=sources[r["trial"]])
        last = run_trial(spec)["rows"][-1]
        assert (bool(last["success"]), last["cycle"]) == (r["success"], r["cycles"])
    assert "a random source per trial" in (tmp_path / "table.md").read_text()
    twice = [*argv[:4], "random,random", *argv[5:]]  # --policies random,random
    assert argv[3:5] == ["--policies", "random"]
    capsys.readouterr()
    assert main(twice) == 0 and "0 trials run" in capsys.readouterr().out
    assert main([*argv, "--seed", "1"]) == 0
    assert len(list((tmp_path / "trials").glob("*.csv"))) == 8
    table_md = (tmp_path / "table.md").read_text()
    assert table_md.count("| random |") == 2 and "| random | off | 2 |" in table_md  # this sweep's trials only


def test_a_trial_that_fails_is_recorded_and_the_study_exits_1_then_resumes(tmp_path, monkeypatch, capsys):
    """A trial that raises is an error record, not a dead sweep: the table holds the others,
    the exit code is 1, and the same command retries it."""
    import policies  # run_trial imports run_episode from here at each call (workers = 1: this process)

    calls = {"n": 0}
    original = policies.run_episode

    def flaky(config, policy, seed, **kw):
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("injected fault")
        return original(config, policy, seed, **kw)

    monkeypatch.setattr(policies, "run_episode", flaky)
    argv = ["two-stage-budget", "--trials", "1", "--cycles", "2", "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "1 failed" in out and "run the same command again" in out
    assert json.loads((tmp_path / "table.json").read_text())["failed_trials"] == 1
    assert len(list((tmp_path / "trials").glob("*.error.json"))) == 1
    assert main(argv) == 0 and "1 trials run (1 retried after failing)" in capsys.readouterr().out
    assert not list((tmp_path / "trials").glob("*.error.json"))
    store = TrialStore(tmp_path)
    assert len(list(store.dir.glob("*.csv"))) == 4


# a study's trials of ~0.5 s (flocking at K = 2): long enough to be caught mid-trial
FAULT_GRID = ["recovery", "--policies", "flocking", "--trials", "4", "--no-progress"]


@pytest.mark.slow
def test_a_worker_sigkilled_mid_trial_costs_a_study_only_that_trial(tmp_path):
    """The compare pool's guarantee, for a study: its worker killed (the OOM killer), the
    trial runs again in a fresh worker and the table is the uninterrupted run's."""
    import os
    import signal

    from test_compare_faults import PY, pool_workers, trial_files, wait_for

    assert main([*FAULT_GRID, "--out", str(tmp_path / "ref")]) == 0
    out = tmp_path / "out"
    cmd = [PY, "-m", "slass_lab.cli", "study", *FAULT_GRID, "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: trial_files(out), timeout=120, what="a first finished trial")
        victim = wait_for(lambda: pool_workers(proc.pid), what="a worker")[0]
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err
    assert f"worker pid {victim} was killed by signal 9 (SIGKILL)" in err and "retrying it in a fresh worker" in err
    assert (out / "table.md").read_text() == (tmp_path / "ref" / "table.md").read_text()


@pytest.mark.slow
def test_a_study_on_ray_writes_the_table_the_local_pool_writes(tmp_path, one_ray_cluster_at_a_time):
    pytest.importorskip("ray")
    argv = ["two-stage-budget", "--trials", "1", "--cycles", "30", "--workers", "2", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "local")]) == 0
    assert main([*argv, "--backend", "ray", "--out", str(tmp_path / "ray")]) == 0
    assert (tmp_path / "ray" / "table.md").read_text() == (tmp_path / "local" / "table.md").read_text()


@pytest.mark.slow
def test_the_learned_study_is_the_learned_report_of_the_same_compare_trials(tmp_path, capsys):
    """The learned study's trials are ``slass compare``'s very trials (compare, given the
    study's trial files, has nothing left to run), and its table is the learned report's
    (``python -m slass_lab.experiments.learned_report``) of those compare outputs."""
    import shutil

    from slass_lab.experiments import learned_report
    from slass_lab.experiments.compare import main as compare_main
    from slass_lab.experiments.studies.learned import policies_for

    study = tmp_path / "study"
    assert main(["learned", "--robots", "1", "--trials", "2", "--out", str(study), "--no-progress"]) == 0
    doc = json.loads((study / "table.json").read_text())
    assert doc["failed_trials"] == 0 and len(doc["records"]) == 2 * 2 * len(policies_for(1))
    assert (study / "success_map_K1.png").stat().st_size > 0
    folders = []
    for setting, extra in (("paper", []), ("random", ["--source", "random"])):
        folders.append(str(tmp_path / setting))
        shutil.copytree(study / "trials", tmp_path / setting / "trials")
        argv = ["--policies", ",".join(policies_for(1)), "--robots", "1", "--trials", "2", *extra]
        capsys.readouterr()
        assert compare_main([*argv, "--workers", "1", "--no-progress", "--out", folders[-1]]) == 0
        assert "\n0 trials run (0 retried after failing), 10 already done" in capsys.readouterr().out
    assert learned_report.main(["--results", *folders, "--out", str(tmp_path / "report")]) == 0
    report = (tmp_path / "report" / "report.md").read_text()
    assert doc["table"] == report and "| random | 1 | learned=mi_imitation_K1 |" in report
