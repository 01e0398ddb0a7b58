"""The small sweeps' inputs: a bad flag is a usage error (exit 2) that writes nothing, an
``--out`` that is a file is refused, and a cell's statistics do not depend on the order in
which the workers finished its trials."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from slass_lab.experiments import nlos_sweep
from slass_lab.experiments.sweep_log import in_trial_order


def test_a_cells_statistics_do_not_depend_on_the_order_the_trials_finished_in():
    """Workers finish in any order and the log keeps it; the CI resamples rows by index, so the
    sweeps put the rows in trial order first (:func:`slass_lab.experiments.sweep_log.in_trial_order`)."""
    rng = np.random.default_rng(0)
    rows = [{"trial": i, "p": 0.1, "likelihood": "gaussian", "success": bool(rng.random() < 0.8),
             "final_error": float(rng.random()), "cycles": 200} for i in range(50)]  # fmt: skip
    shuffled = [rows[i] for i in rng.permutation(50)]
    cell = [0.1], ["gaussian"]
    assert nlos_sweep.table(in_trial_order(shuffled), *cell) == nlos_sweep.table(rows, *cell)
    # the premise: the order alone moves the CI (some swap of two neighbouring trials changes the table)
    swaps = (rows[:i] + [rows[i + 1], rows[i]] + rows[i + 2 :] for i in range(49))
    assert any(nlos_sweep.table(swapped, *cell) != nlos_sweep.table(rows, *cell) for swapped in swaps)


@pytest.mark.parametrize(
    "module, argv",
    [
        ("slass_lab.experiments.nlos_sweep", ["--trials", "-2"]),
        ("slass_lab.experiments.nlos_sweep", ["--robots", "0"]),
        ("slass_lab.experiments.nlos_sweep", ["--probabilities", "2"]),
        ("slass_lab.experiments.nlos_sweep", ["--likelihoods", "foo"]),
        ("slass_lab.experiments.recovery_sweep", ["--trials", "0"]),
        ("slass_lab.experiments.team_size", ["--workers", "0"]),
        ("slass_lab.experiments.two_stage_budget", ["--cycles", "0"]),
        ("slass_lab.experiments.decentralised", ["--workers", "-1"]),
        # a value listed twice would count its trials twice (and narrow the CIs): refused
        ("slass_lab.experiments.team_size", ["--robots", "1,1"]),
        ("slass_lab.experiments.nlos_sweep", ["--probabilities", "0,0"]),
        ("slass_lab.experiments.nlos_sweep", ["--likelihoods", "robust,robust"]),
        ("slass_lab.experiments.decentralised", ["--robots", "1,1"]),
        ("slass_lab.experiments.decentralised", ["--modes", "central,central"]),
        # seeds and sizes out of range, before --out is made
        *[
            (f"slass_lab.experiments.{m}", ["--base-seed", "-1"])
            for m in ("team_size", "nlos_sweep", "decentralised", "recovery_sweep", "two_stage_budget")
        ],
        ("slass_lab.experiments.team_size", ["--robots", "1000000"]),
        ("slass_lab.experiments.decentralised", ["--robots", "2,1000000"]),
        ("slass_lab.experiments.nlos_sweep", ["--robots", "1000000"]),
        ("slass_lab.experiments.recovery_sweep", ["--robots", "1000000"]),
        ("slass_lab.experiments.nlos_sweep", ["--probabilities", "nan"]),
        *[
            (f"slass_lab.experiments.{m}", ["--trials", "1000000000"])
            for m in ("team_size", "nlos_sweep", "decentralised", "recovery_sweep", "two_stage_budget")
        ],
        ("slass_lab.benchmarks.bench_learned", ["--cycles", "0"]),
        ("slass_lab.benchmarks.bench_learned", ["--repeats", "0"]),
        ("slass_lab.benchmarks.bench_vector", ["--steps", "-1"]),
        ("slass_lab.benchmarks.bench_training", ["--repeats", "0"]),
    ],
)
def test_a_bad_sweep_flag_is_a_usage_error_that_writes_nothing(module, argv, tmp_path, capsys):
    out = tmp_path / "out"
    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(out)] if module.startswith("slass_lab.experiments") else argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "usage:" in err and argv[0] in err
    assert not out.exists()


@pytest.mark.parametrize("module", ["nlos_sweep", "recovery_sweep", "team_size", "two_stage_budget", "decentralised"])
def test_an_out_that_is_a_file_is_a_usage_error(module, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    with pytest.raises(SystemExit) as e:
        importlib.import_module(f"slass_lab.experiments.{module}").main(["--out", str(afile)])
    assert e.value.code == 2 and "--out" in capsys.readouterr().err and afile.read_text() == "keep\n"


def test_another_base_seed_or_cycle_count_runs_its_own_trials(tmp_path):
    """A rerun on the same --out with another --base-seed (or --cycles) must not reuse the trials
    of the first: its table is built from trials of its own seeds."""
    from slass_lab.experiments import two_stage_budget
    from slass_lab.experiments.sweep_log import load_rows

    common = ["--out", str(tmp_path), "--trials", "1", "--cycles", "3"]
    two_stage_budget.main(common)
    first = load_rows(tmp_path / "trials.jsonl")
    two_stage_budget.main([*common[:-1], "4", "--base-seed", "9"])
    rows = load_rows(tmp_path / "trials.jsonl")
    assert len(rows) == 2 * len(first)  # the second sweep ran its own trials
    assert {r["sweep"] for r in rows} == {first[0]["sweep"], rows[-1]["sweep"]} and len({r["sweep"] for r in rows}) == 2


def test_a_second_sweep_on_the_same_out_is_refused(tmp_path, capsys):
    from slass_lab.experiments.lock import SweepLock

    with SweepLock(tmp_path, "the first sweep"):
        with pytest.raises(SystemExit) as e:
            nlos_sweep.main(["--out", str(tmp_path), "--trials", "1"])
    assert e.value.code == 2 and "another sweep is running" in capsys.readouterr().err
