"""Training runs as jobs (``slass train ALGO --seeds ...``, the campaign): the flags, a
worker SIGKILLed mid-run on the local pool and on Ray (the run resumes from its checkpoint on
another worker), and the same weights on every backend for the same seed."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from test_campaign import TINY_FLAGS  # noqa: E402

from slass_env import parallel  # noqa: E402
from train.cli import main as train_main  # noqa: E402

PY = sys.executable


def sweep_argv(out: Path, seeds: str, steps: int, *extra: str) -> list[str]:
    return ["ppo", "--seeds", seeds, *TINY_FLAGS, "--total-timesteps", str(steps), "--out", str(out), *extra]


def weights(run_dir: Path) -> dict:
    """The trained agent's tensors (the safe .pt format of the run record)."""
    state = torch.load(run_dir / "final_model.pt", map_location="cpu", weights_only=True)
    return {k: v for k, v in state.items() if isinstance(v, torch.Tensor)} if isinstance(state, dict) else state


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def attempts(run_dir: Path) -> list[int]:
    """The pids of the workers that ran the run, from its log (one line per attempt)."""
    return [int(m) for m in re.findall(r"^attempt on \S+ pid (\d+)", (run_dir / "train.log").read_text(), re.M)]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--parallel", "0"], "--parallel: expected a positive integer"),
        (["--address", "auto"], "--address joins a Ray cluster: it needs --backend ray"),
        (["--backend", "dask"], "--backend: invalid choice"),
        (["--seed", "3"], "--seed with --seeds"),
        (["--ship-as", "x"], "--ship-as with --seeds"),
        (["--num-robots", "0"], "--num-robots must be >= 1"),
        (["--lock-wait", "nan"], "--lock-wait"),
    ],
)
def test_bad_sweep_flags_exit_2_with_a_usage_line_before_anything_is_written(tmp_path, capsys, extra, message):
    assert train_main(sweep_argv(tmp_path / "out", "0,1", 256, *extra)) == 2
    err = capsys.readouterr().err
    assert "usage: slass train" in err and message in err
    assert not (tmp_path / "out").exists()


def test_repeated_seeds_are_a_usage_error(tmp_path, capsys):
    assert train_main(sweep_argv(tmp_path / "out", "0,1,0", 256)) == 2
    assert "repeats ['0']" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_jobs_reject_bad_backends_and_worker_counts():
    def job(x):
        return x

    for kwargs, message in [
        ({"backend": "dask"}, "backend: unknown 'dask'"),
        ({"workers": 0}, "workers: expected an integer >= 1"),
        ({"address": "auto"}, "address: joins a Ray cluster"),
    ]:
        with pytest.raises(ValueError, match=message):
            list(parallel.run_jobs(job, [1], failed=lambda item, why: why, **kwargs))


def test_fresh_jobs_each_run_in_a_process_of_their_own():
    pids = list(parallel.run_jobs(_pid_of, [0, 1, 2], workers=2, failed=None, fresh=True))
    assert len(set(pids)) == 3 and os.getpid() not in pids
    reused = list(parallel.run_jobs(_pid_of, [0, 1, 2, 3], workers=1, failed=None))
    assert len(set(reused)) == 1  # without fresh, one worker runs them all


def _pid_of(_item: int) -> int:
    return os.getpid()


def _wait_for_a_checkpoint_then_kill_its_worker(proc: subprocess.Popen, run_dir: Path, timeout: float) -> tuple:
    """The pid of the worker training ``run_dir`` SIGKILLed once it has written a checkpoint;
    (pid, the checkpoint's timesteps)."""
    state = run_dir / "checkpoints" / "state.json"
    deadline = time.time() + timeout
    while not (state.exists() and (run_dir / "train.log").exists() and attempts(run_dir)):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no checkpoint in time"
        time.sleep(0.05)
    victim = attempts(run_dir)[0]
    reached = json.loads(state.read_text())["timesteps"]
    os.kill(victim, signal.SIGKILL)  # what the OOM killer, or a lost node, does
    return victim, reached


def _assert_resumed(run_dir: Path, victim: int, reached: int, total: int) -> None:
    pids = attempts(run_dir)
    assert len(pids) == 2 and pids[0] == victim and pids[1] != victim  # run again, on another worker
    meta = json.loads((run_dir / "metadata.json").read_text())
    assert meta["resumed_from"] is not None and reached <= meta["resumed_from"] < total  # from its checkpoint
    assert meta["resumed_from"] % 256 == 0 and meta["total_timesteps"] == total


#: Long enough (seconds of training) that the kill lands mid-run, after the first checkpoint.
FAULT_STEPS = 6144
#: No evaluations during the fault tests' runs (the later flag wins): only the training counts.
NO_EVAL = ("--eval-freq", "0")


@pytest.mark.slow
def test_a_local_worker_sigkilled_mid_run_is_retried_and_the_run_resumes(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [PY, "-m", "slass_lab.cli", "train", *sweep_argv(out, "0", FAULT_STEPS, *NO_EVAL)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        victim, reached = _wait_for_a_checkpoint_then_kill_its_worker(proc, out / "ppo_K1_s0", 120)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, stderr
    assert f"worker pid {victim} was killed by signal 9 (SIGKILL) running run ppo_K1_s0" in stderr
    assert "retrying it in a fresh worker (attempt 2 of 3)" in stderr
    assert f"ppo_K1_s0: trained ({FAULT_STEPS} steps, resumed from" in stdout
    _assert_resumed(out / "ppo_K1_s0", victim, reached, FAULT_STEPS)


@pytest.mark.slow
@pytest.mark.usefixtures("one_ray_cluster_at_a_time")
def test_a_ray_worker_sigkilled_mid_run_is_retried_and_the_run_resumes(tmp_path):
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'slass[ray]')")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [PY, "-m", "slass_lab.cli", "train", *sweep_argv(out, "0", FAULT_STEPS, *NO_EVAL, "--backend", "ray")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        victim, reached = _wait_for_a_checkpoint_then_kill_its_worker(proc, out / "ppo_K1_s0", 180)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, stderr
    assert f"ppo_K1_s0: trained ({FAULT_STEPS} steps, resumed from" in stdout
    _assert_resumed(out / "ppo_K1_s0", victim, reached, FAULT_STEPS)


@pytest.mark.slow
@pytest.mark.usefixtures("one_ray_cluster_at_a_time")
def test_the_same_seeds_give_the_same_weights_in_process_on_the_pool_and_on_ray(tmp_path, capsys):
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'slass[ray]')")
    steps = "512"
    assert train_main(sweep_argv(tmp_path / "pool", "0,1", int(steps), "--parallel", "2")) == 0
    assert train_main(sweep_argv(tmp_path / "ray", "0,1", int(steps), "--backend", "ray", "--parallel", "2")) == 0
    flags = [*TINY_FLAGS, "--total-timesteps", steps, "--out", str(tmp_path / "here"), "--run-name", "ppo_K1_s0"]
    assert train_main(["ppo", *flags, "--seed", "0"]) == 0  # slass train by hand, in this process
    capsys.readouterr()
    for seed in (0, 1):
        pool = weights(tmp_path / "pool" / f"ppo_K1_s{seed}")
        assert same_weights(pool, weights(tmp_path / "ray" / f"ppo_K1_s{seed}")), seed
    assert same_weights(weights(tmp_path / "pool" / "ppo_K1_s0"), weights(tmp_path / "here" / "ppo_K1_s0"))
    assert not same_weights(weights(tmp_path / "pool" / "ppo_K1_s0"), weights(tmp_path / "pool" / "ppo_K1_s1"))


def test_a_resumed_run_is_a_function_of_its_checkpoint(tmp_path, capsys):
    """What a resume guarantees (train.resume): not the uninterrupted run's weights (the envs
    restart their episodes), but the same weights from the same checkpoint, every time."""
    flags = [*TINY_FLAGS, "--seed", "0", "--out", str(tmp_path / "a"), "--run-name", "run"]
    assert train_main(["ppo", *flags, "--total-timesteps", "256"]) == 0  # its checkpoint at 256
    (tmp_path / "a" / "run" / "metadata.json").unlink()  # as if killed after the checkpoint
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    for copy in ("a", "b"):
        more = [*flags, "--total-timesteps", "768", "--resume"]
        assert train_main(["ppo", *[str(tmp_path / copy) if f == str(tmp_path / "a") else f for f in more]]) == 0
    whole = [*flags, "--total-timesteps", "768"]
    assert train_main(["ppo", *[str(tmp_path / "c") if f == str(tmp_path / "a") else f for f in whole]]) == 0
    capsys.readouterr()
    a, b, c = (weights(tmp_path / x / "run") for x in "abc")
    assert json.loads((tmp_path / "b" / "run" / "metadata.json").read_text())["resumed_from"] == 256
    assert same_weights(a, b)
    assert not same_weights(a, c)  # the uninterrupted run's differ


def _descendants(pid: int) -> list[int]:
    parents = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parents[int(d.name)] = int((d / "stat").read_text().rpartition(")")[2].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    out, frontier = [], [pid]
    while frontier:
        children = [c for c, p in parents.items() if p in frontier]
        out += children
        frontier = children
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _maps_torch(pid: int) -> bool:
    try:
        return "libtorch" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _parent(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[1])
    except (OSError, ValueError, IndexError):
        return -1


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_no_trainer_or_collector_outlives_its_sweep(tmp_path, sig):
    """The sweep alone killed (SIGKILL: no handler runs) while a DAgger run collects with two
    processes: its worker and both collectors die with it, and the run's lock is free again."""
    out = tmp_path / "out"
    flags = ["dagger", "--seeds", "0", "--out", str(out), "--num-robots", "1", "--max-cycles", "500",
             "--num-robot-particles", "20", "--num-source-particles", "20", "--demo-episodes", "400",
             "--workers", "2", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen([PY, "-m", "slass_lab.cli", "train", *flags], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    family: list[int] = []
    try:
        deadline = time.time() + 120
        collecting: list[int] = []
        while len(collecting) < 2:  # both collectors past their set-up (torch is imported after it)
            assert proc.poll() is None and time.time() < deadline, "no collecting processes in time"
            family = [p for p in _descendants(proc.pid) if _alive(p)]
            collecting = [p for p in family if _maps_torch(p) and _parent(p) in family]
            time.sleep(0.1)
        time.sleep(1.0)
        family = [p for p in _descendants(proc.pid) if _alive(p)]
        assert len(family) >= 4  # the pool worker, its two collectors and their resource tracker
        os.kill(proc.pid, sig)  # the sweep alone, not its process group
        proc.wait(timeout=30)
        deadline = time.time() + 20
        while any(_alive(p) for p in family):
            assert time.time() < deadline, f"{[p for p in family if _alive(p)]} outlived the sweep"
            time.sleep(0.1)
    finally:
        for p in family:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    from train.record import lock_run

    lock_run(out / "dagger_K1_s0").close()  # nobody holds the run
