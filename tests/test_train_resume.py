"""``slass train ... --resume``: a run killed mid-way continues from its latest checkpoint."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3.common.save_util import load_from_zip_file  # noqa: E402
from test_train import params, same_params, tiny_args  # noqa: E402

from train import ppo_central, sac_central  # noqa: E402
from train.envs import train_config  # noqa: E402
from train.resume import restore  # noqa: E402


def assert_same_optimiser_state(live: dict, saved: dict, name: str) -> None:
    """``live`` (an optimiser's ``state_dict()``) equals the checkpoint's ``saved`` one exactly: the
    param_groups' hyperparameters and every per-parameter state tensor; ``saved`` is not empty
    (the optimiser has stepped, so a restore that dropped it leaves a fresh, empty state)."""
    assert saved["state"] and all(float(s["step"]) > 0 for s in saved["state"].values()), name
    assert live["param_groups"] == saved["param_groups"], name
    assert live["state"].keys() == saved["state"].keys(), name
    for i, want in saved["state"].items():
        got = live["state"][i]
        assert got.keys() == want.keys(), (name, i)
        for key, value in want.items():
            if isinstance(value, torch.Tensor):
                assert got[key].dtype == value.dtype and torch.equal(got[key], value), (name, i, key)
            else:
                assert got[key] == value, (name, i, key)


@pytest.mark.parametrize("module", [sac_central, ppo_central])
def test_resume_continues_the_checkpointed_weights_optimiser_and_history(module, tmp_path):
    # PPO: 64-step rollouts (16 per env), so that the last checkpoint (128 steps) follows an update: optimiser state
    over = {"n_steps": 16} if module is ppo_central else {}
    first = tiny_args(module, tmp_path, run_name="run", checkpoint_freq=64, eval_freq=64, num_envs=4, **over)
    a = module.train(first)["model"]
    state = json.loads((tmp_path / "run" / "checkpoints" / "state.json").read_text())
    assert 0 < state["timesteps"] <= a.num_timesteps and state["eval"]["history"]
    # a fresh model restored from the checkpoint holds its weights and step count
    fresh = module.make_model(first, module.make_venv(first, train_config(first)))
    restored = restore(fresh, tmp_path / "run" / "checkpoints")
    assert restored["timesteps"] == fresh.num_timesteps == state["timesteps"]
    ckpt = module.make_model(first, fresh.get_env())
    ckpt.set_parameters(str(tmp_path / "run" / "checkpoints" / state["model"]))
    assert same_params(params(fresh), params(ckpt))
    # and its optimisers' state (Adam's moments and step counts, the learning rates), as the zip holds it
    saved = load_from_zip_file(str(tmp_path / "run" / "checkpoints" / state["model"]))[1]
    if module is sac_central:
        optimisers = {
            "actor.optimizer": fresh.actor.optimizer,
            "critic.optimizer": fresh.critic.optimizer,
            "ent_coef_optimizer": fresh.ent_coef_optimizer,
        }
    else:
        optimisers = {"policy.optimizer": fresh.policy.optimizer}
    assert set(optimisers) == {k for k in saved if k != "policy"}  # every optimiser the checkpoint holds
    for name, optimiser in optimisers.items():
        assert_same_optimiser_state(optimiser.state_dict(), saved[name], name)
    if module is sac_central:
        # every transition but the step being taken (SB3 stores it after the callbacks)
        stored = fresh.replay_buffer.size() * first.num_envs
        assert state["timesteps"] - first.num_envs <= stored <= state["timesteps"]
        saved = load_from_zip_file(str(tmp_path / "run" / "checkpoints" / state["model"]))[2]["log_ent_coef"]
        assert float(fresh.log_ent_coef.detach()) == float(saved.detach()) != 0.0  # the tuned entropy coefficient too
    more = dataclasses.replace(first, total_timesteps=3 * a.num_timesteps, resume=True)
    out = module.train(more)
    meta = json.loads((tmp_path / "run" / "metadata.json").read_text())
    assert meta["resumed_from"] == state["timesteps"]
    assert out["model"].num_timesteps >= more.total_timesteps
    assert len(meta["eval_history"]) > len(state["eval"]["history"])  # the history went on
    assert meta["eval_history"][: len(state["eval"]["history"])] == state["eval"]["history"]


def test_resume_refuses_a_checkpoint_of_another_model(tmp_path):
    sac_central.train(tiny_args(sac_central, tmp_path, run_name="run", checkpoint_freq=64, num_envs=4))
    other = tiny_args(sac_central, tmp_path, run_name="run", num_robots=3, resume=True, num_envs=4)
    with pytest.raises(ValueError, match="does not fit"):
        sac_central.train(other)


def test_resume_without_a_checkpoint_starts_afresh(tmp_path):
    out = sac_central.train(tiny_args(sac_central, tmp_path, run_name="run", resume=True, num_envs=4))
    assert json.loads((out["run_dir"] / "metadata.json").read_text())["resumed_from"] is None


@pytest.mark.slow
def test_a_killed_run_resumes_and_finishes(tmp_path):
    cmd = [sys.executable, "-m", "slass_lab.cli", "train", "sac", "--out", str(tmp_path), "--run-name", "run",
           "--num-robots", "2", "--num-robot-particles", "10", "--num-source-particles", "10", "--max-cycles", "50",
           "--num-envs", "4", "--learning-starts", "100", "--batch-size", "32", "--buffer-size", "5000",
           "--net-arch", "16", "16", "--eval-freq", "0", "--checkpoint-freq", "200", "--no-progress",
           "--total-timesteps", "1000000"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    state_path = tmp_path / "run" / "checkpoints" / "state.json"
    deadline = time.time() + 240
    while not (state_path.exists() and json.loads(state_path.read_text())["timesteps"] >= 400):
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        assert time.time() < deadline, "no checkpoint within 240 s"
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGKILL)  # the real fault: no clean-up runs
    proc.wait()
    reached = json.loads(state_path.read_text())["timesteps"]
    total = reached + 200
    cmd[cmd.index("1000000")] = str(total)
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    meta = json.loads((tmp_path / "run" / "metadata.json").read_text())
    assert meta["resumed_from"] == reached and meta["total_timesteps"] >= total
    assert np.isfinite(meta["wall_time_s"])


class _FakeModel:
    """Just what ResumableCheckpoint touches: each save writes a payload naming its timestep."""

    def __init__(self):
        self.num_timesteps = 0
        self.replay_buffer = object()
        self.fail_buffer_write = False

    def save(self, path):
        with open(path, "wb") as f:
            f.write(b"model %d" % self.num_timesteps)

    def save_replay_buffer(self, path):
        with open(path, "wb") as f:
            f.write(b"buffer %d " % self.num_timesteps)
            if self.fail_buffer_write:  # killed mid-write: half a buffer on disk
                raise KeyboardInterrupt
            f.write(b"complete")


def _checkpointer(tmp_path):
    from train.resume import ResumableCheckpoint

    cb = ResumableCheckpoint(1, tmp_path / "checkpoints", "sac")
    cb.model = _FakeModel()
    return cb


def _named_files_are_whole(tmp_path, steps):
    state = json.loads((tmp_path / "checkpoints" / "state.json").read_text())
    assert state["timesteps"] == steps
    assert (tmp_path / "checkpoints" / state["model"]).read_bytes() == b"model %d" % steps
    assert (tmp_path / "checkpoints" / state["replay_buffer"]).read_bytes() == b"buffer %d complete" % steps


def test_a_kill_during_the_replay_buffer_write_leaves_the_previous_checkpoint_whole(tmp_path):
    cb = _checkpointer(tmp_path)
    cb.model.num_timesteps = 100
    cb.save()
    cb.model.num_timesteps, cb.model.fail_buffer_write = 200, True
    with pytest.raises(KeyboardInterrupt):
        cb.save()
    _named_files_are_whole(tmp_path, 100)  # state.json still names checkpoint 100, and its buffer is intact


def test_a_kill_after_the_buffer_but_before_the_state_keeps_model_and_buffer_together(tmp_path, monkeypatch):
    import train.resume as resume

    cb = _checkpointer(tmp_path)
    cb.model.num_timesteps = 100
    cb.save()
    cb.model.num_timesteps = 200
    monkeypatch.setattr(resume, "write_json", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        cb.save()
    _named_files_are_whole(tmp_path, 100)  # not the older weights with the newer buffer
    monkeypatch.undo()
    cb.model.num_timesteps = 300
    cb.save()
    _named_files_are_whole(tmp_path, 300)
    assert len(list((tmp_path / "checkpoints").glob("*replay_buffer.pkl"))) == 1  # the older buffers are gone


@pytest.mark.parametrize(
    "content, message",
    [
        ("[1, 2]", "must hold a JSON object"),
        ('{"timesteps": 10, "model": "a.zip", "train_seconds": "abc"}', "'train_seconds'"),
        ('{"timesteps": 10, "model": "a.zip", "train_seconds": 1, "eval": {"history": 5}}', "'eval'"),
        ('{"timesteps": 1024}', "'model'"),
        ('{"timesteps": -1, "model": "a.zip"}', "'timesteps'"),
        ('{"timesteps": 10, "model": "a.zip", "replay_buffer": 3}', "'replay_buffer'"),
        ('{"timesteps": 10, "mod', "is unreadable"),
    ],
)
def test_a_malformed_state_json_is_refused_naming_the_file(tmp_path, content, message):
    ckpt = tmp_path / "checkpoints"
    ckpt.mkdir()
    (ckpt / "state.json").write_text(content)
    with pytest.raises(ValueError, match=message) as e:
        restore(None, ckpt)
    assert str(ckpt / "state.json") in str(e.value)


@pytest.mark.parametrize("content", ["[1]", '{"rounds": 2', "\xff"])
def test_a_malformed_dagger_rounds_file_is_refused_naming_it(tmp_path, content):
    from train import dagger_central

    (tmp_path / "config.json").write_text(content, encoding="latin-1")
    with pytest.raises(ValueError, match=r"rounds' settings .*config\.json"):
        dagger_central._check_round_settings(tmp_path, None)


def test_a_checkpoint_holds_the_best_weights_of_its_best_score(tmp_path):
    """The best weights go into the checkpoint beside the best score they earned (a resume no
    longer reads best_model.zip, which a later evaluation may have replaced, or a kill cut)."""
    from train.evaluation import SeededEvalCallback
    from train.resume import ResumableCheckpoint, read_state

    class _Eval:
        best_state = {"w": torch.arange(3.0)}

        def state(self):
            return {"history": [{"score": 0.5}], "best_score": 0.5, "best_timestep": 100}

    cb = ResumableCheckpoint(1, tmp_path / "checkpoints", "sac", eval_cb=_Eval())
    cb.model = _FakeModel()
    cb.model.num_timesteps = 100
    cb.save()
    state = read_state(tmp_path / "checkpoints" / "state.json")
    assert state["best_weights"] == "sac_100_steps_best.pt"
    (tmp_path / "best_model.zip").write_bytes(b"PK\x03\x04 cut")  # a best_model.zip cut by a kill
    ev = SeededEvalCallback.__new__(SeededEvalCallback)
    ev.eval_freq, ev.best_path = 50, tmp_path / "best_model.zip"
    ev.restore(state["eval"], 100, tmp_path / "checkpoints" / state["best_weights"])
    assert ev.best_score == 0.5 and torch.equal(ev.best_state["w"], torch.arange(3.0))


def test_a_run_is_never_trained_twice_at_once(tmp_path):
    """A second trainer on a run that one is training (a campaign's, or a resume by hand) is
    refused before it changes anything (slass train exits 2)."""
    from train.record import RUN_LOCK, lock_run

    held = lock_run(tmp_path / "run")
    try:
        with pytest.raises(ValueError, match="another slass train is training this run"):
            sac_central.train(tiny_args(sac_central, tmp_path, run_name="run", num_envs=4))
        with pytest.raises(ValueError, match="another slass train is training this run"):
            lock_run(tmp_path / "run")
    finally:
        held.close()
    sac_central.train(tiny_args(sac_central, tmp_path, run_name="run", num_envs=4))  # free again: it trains
    assert (tmp_path / "run" / RUN_LOCK).exists() and (tmp_path / "run" / "metadata.json").exists()
