"""``python -m train.campaign``: the plan's commands, finished runs skipped, a locked run left to its owner."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time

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


def test_finished_and_locked_runs_are_skipped(tmp_path, capsys, monkeypatch):
    (tmp_path / "ppo_K1_s0").mkdir()
    (tmp_path / "ppo_K1_s0" / "metadata.json").write_text(json.dumps({}))
    ran = []
    monkeypatch.setattr(campaign, "_train", lambda cmd, lock_fd: ran.append(cmd) or 0)
    with open(tmp_path / "ppo_K1_s1.lock", "w") as held:  # another campaign trains this one
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert campaign.main(["--out", str(tmp_path), "--only", "ppo_K1"]) == 0
    out = capsys.readouterr().out
    assert "ppo_K1_s0: done" in out and "ppo_K1_s1: running in another campaign, skipped" in out
    assert len(ran) == 1 and "ppo_K1_s2" in ran[0]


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


CAMPAIGN_WITH_A_SLEEPING_TRAINER = """
import sys
from pathlib import Path
from train import campaign
out = Path(sys.argv[1])
def trainer(run, out):  # as slass train: leads its group, starts a worker, writes both pids, trains long
    return [sys.executable, "-c",
            "import os, subprocess, sys, time; from train.cli import _stop_the_group_on_sigterm; "
            "_stop_the_group_on_sigterm(); "
            "w = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)']); "
            f"open({str(out / 'child.pid')!r}, 'w').write(f'{{os.getpid()}} {{w.pid}}'); time.sleep(120)"]
campaign.run_command = trainer
sys.exit(campaign.main(["--out", str(out), "--only", "ppo_K2_s0"]))
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie has exited
        return f.read().split(") ")[1][0] != "Z"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_no_trainer_outlives_its_campaign_and_a_run_is_never_trained_twice(tmp_path, sig):
    """The real faults: SIGTERM (the campaign stops its trainer) and SIGKILL (no handler runs:
    the kernel's parent-death signal stops it). While the trainer lives, its lock holds."""
    first = subprocess.Popen([sys.executable, "-c", CAMPAIGN_WITH_A_SLEEPING_TRAINER, str(tmp_path)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    pid_file = tmp_path / "child.pid"
    deadline = time.time() + 60
    while not (pid_file.exists() and len(pid_file.read_text().split()) == 2):
        assert first.poll() is None and time.time() < deadline, first.communicate()
        time.sleep(0.1)
    child, worker = (int(p) for p in pid_file.read_text().split())
    second = subprocess.run([sys.executable, "-c", CAMPAIGN_WITH_A_SLEEPING_TRAINER, str(tmp_path)],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert "running in another campaign, skipped" in second.stdout  # the same run is not started twice
    os.kill(first.pid, sig)
    first.wait(timeout=60)
    deadline = time.time() + 30
    while _alive(child) or _alive(worker):
        assert time.time() < deadline, f"the trainer {child} or its worker {worker} outlived its campaign"
        time.sleep(0.1)
