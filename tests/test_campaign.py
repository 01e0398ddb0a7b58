"""``python -m train.campaign``: the plan's commands, its flags, and its runs as jobs on the
local pool (finished runs skipped, a run another trainer holds reported and left alone, the
summary table). The faults (a worker killed mid-run, on the pool and on Ray) are in
``test_train_sweep.py``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from train import campaign


def test_plan_covers_every_algorithm_k_and_three_seeds():
    groups = {}
    for run in campaign.PLAN:
        groups.setdefault(run.group, set()).add(run.seed)
    assert {"ppo_K1", "ppo_K2", "ppo_K3", "sac_K1", "sac_K2", "sac_K3", "ppo_shared_K3"} <= set(groups)
    assert {"dagger_central_K1", "dagger_central_K2"} <= set(groups)
    assert all(seeds == {0, 1, 2} for seeds in groups.values())
    assert len({r.name for r in campaign.PLAN}) == len(campaign.PLAN)


def test_dry_run_prints_resumable_commands(tmp_path, capsys):
    assert campaign.main(["--out", str(tmp_path), "--dry-run", "--only", "ppo_K2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and all(line.endswith("--resume") and "--reward-separation 1.0 " in line for line in lines)
    assert not list(tmp_path.iterdir())  # nothing written


def test_unknown_run_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        campaign.main(["--out", str(tmp_path), "--only", "dqn_K2"])
    assert e.value.code == 2 and "unknown run" in capsys.readouterr().err


def test_dagger_runs_take_the_shipped_agents_commands_and_parse(tmp_path, capsys):
    import json

    from policies.learned.names import MODELS_DIR
    from train import dagger_central
    from train.flags import parse_args

    assert campaign.main(["--out", str(tmp_path), "--dry-run", "--only", "dagger_central_K2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and all("train dagger --num-robots 2 --num-robot-particles 50" in line for line in lines)
    for run in (r for r in campaign.PLAN if isinstance(r, campaign.DaggerRun)):
        args = parse_args(dagger_central.Args, run.argv(tmp_path)[1:], "x", check=dagger_central.check_args)
        assert (args.num_robots, args.seed, args.run_name) == (run.k, run.seed, run.name)
    for k in (1, 2):  # the shipped agent's run is the plan's, with the same settings
        meta = json.loads((MODELS_DIR / f"mi_imitation_K{k}.json").read_text())
        run = next(r for r in campaign.PLAN if r.name == meta["selected"]["run"])
        shipped = parse_args(dagger_central.Args, meta["argv"], "x")
        planned = parse_args(dagger_central.Args, run.argv(tmp_path)[1:], "x")
        assert dagger_central._round_settings(shipped) == dagger_central._round_settings(planned)


def test_an_out_that_is_a_file_is_a_usage_error(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    with pytest.raises(SystemExit) as e:
        campaign.main(["--out", str(afile), "--dry-run"])
    assert e.value.code == 2 and "--out" in capsys.readouterr().err and afile.read_text() == "keep\n"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--address", "127.0.0.1:6379"], "--address joins a Ray cluster: it needs --backend ray"),
        (["--workers", "0"], "--workers: expected a positive integer"),
        (["--backend", "dask"], "--backend: invalid choice"),
        (["--lock-wait", "-1"], "--lock-wait: expected seconds >= 0"),
    ],
)
def test_bad_backend_flags_are_usage_errors(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        campaign.main(["--out", str(tmp_path / "out"), "--only", "ppo_K1_s0", *argv])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("usage: python -m train.campaign") and message in err
    assert not (tmp_path / "out").exists()  # nothing written


#: A training run of a few seconds (K = 1, a 10 x 10 filter, 16-unit networks).
TINY_FLAGS = [
    "--num-robots", "1", "--num-robot-particles", "10", "--num-source-particles", "10", "--max-cycles", "50",
    "--eval-num-robot-particles", "10", "--eval-num-source-particles", "10",
    "--n-eval-episodes", "1", "--n-eval-random-source", "1", "--eval-freq", "256",
    "--n-steps", "64", "--num-envs", "4", "--batch-size", "64", "--n-epochs", "2", "--net-arch", "16", "16",
    "--checkpoint-freq", "256", "--no-progress",
]  # fmt: skip


@dataclass(frozen=True)
class TinyRun(campaign.Run):
    """A plan's run on the tiny settings: the campaign's machinery, seconds of training."""

    def argv(self, out: Path) -> list[str]:
        return [self.algo, *TINY_FLAGS, "--seed", str(self.seed), "--total-timesteps", str(self.steps),
                "--out", str(out), "--run-name", self.name]  # fmt: skip


def test_a_campaign_skips_finished_runs_trains_the_rest_and_fails_a_held_run_untouched(tmp_path, capsys, monkeypatch):
    from train.record import lock_run

    plan = [TinyRun("ppo", 1, s, 512) for s in (0, 1, 2)]
    monkeypatch.setattr(campaign, "PLAN", plan)
    out = tmp_path / "runs"
    (out / "ppo_K1_s0").mkdir(parents=True)
    (out / "ppo_K1_s0" / "metadata.json").write_text(json.dumps({"total_timesteps": 7}))
    held = lock_run(out / "ppo_K1_s2")  # another campaign's trainer holds this run
    try:
        code = campaign.main(["--out", str(out), "--workers", "1", "--lock-wait", "0"])
    finally:
        held.close()
    lines = capsys.readouterr().out.splitlines()
    assert code == 1  # a run failed
    assert "ppo_K1_s0: done" in lines
    assert any(line.startswith("[") and "ppo_K1_s1: trained (512 steps" in line for line in lines)
    failed = next(line for line in lines if "ppo_K1_s2: failed" in line)
    assert "another slass train is training this run now" in failed and ".train.lock" in failed
    assert sorted(p.name for p in (out / "ppo_K1_s2").iterdir()) == [".train.lock"]  # untouched
    table = lines[lines.index(next(line for line in lines if line.startswith("run "))) :]
    assert table[0].split() == ["run", "status", "steps", "final", "eval", "(success)", "wall", "time"]
    rows = {line.split()[0]: line.split() for line in table[2:]}
    assert set(rows) == {"ppo_K1_s1", "ppo_K1_s2"} and rows["ppo_K1_s1"][1:3] == ["trained", "512"]
    meta = json.loads((out / "ppo_K1_s1" / "metadata.json").read_text())
    assert meta["total_timesteps"] == 512 and meta["resumed_from"] is None
    assert meta["final_eval"] is not None and rows["ppo_K1_s1"][3] == next(iter(meta["final_eval"]))
    # the held run, once free, trains on the next campaign; the finished ones are skipped
    assert campaign.main(["--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert {"ppo_K1_s0: done", "ppo_K1_s1: done"} <= set(lines)
    assert json.loads((out / "ppo_K1_s2" / "metadata.json").read_text())["total_timesteps"] == 512
