"""``python -m train.campaign``: the plan's commands, finished runs skipped, a locked run left to its owner."""

from __future__ import annotations

import fcntl
import json

import pytest

from train import campaign

FINISHED = type("Finished", (), {"returncode": 0})()  # what subprocess.run returns for a run that ended well


def test_plan_covers_every_algorithm_k_and_three_seeds():
    groups = {}
    for run in campaign.PLAN:
        groups.setdefault(run.group, set()).add(run.seed)
    assert {"ppo_K1", "ppo_K2", "ppo_K3", "sac_K1", "sac_K2", "sac_K3", "ppo_shared_K3"} <= set(groups)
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
    monkeypatch.setattr(campaign.subprocess, "run", lambda cmd: ran.append(cmd) or FINISHED)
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
