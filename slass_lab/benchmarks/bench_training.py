"""End-to-end training speed before and after the batched env, measured side by side in one run.

``slass train ppo --num-robots 2`` (K = 2 on the training filter, 50x50 particles) learns
for a fixed number of env steps along three routes, each in a fresh process:

* **after**: today's defaults: the batched vector env (16 envs in one array computation),
  PPO with rollouts of 256 steps per env and minibatches of 256;
* **before, this code**: the route of release 0.1 on today's filter: one env in SB3's
  ``DummyVecEnv`` (``--vec-env dummy --num-envs 1``) with 0.1's PPO settings (rollouts of
  2,048 steps, minibatches of 64);
* **before, release 0.1**: the 0.1 code itself (commit :data:`RELEASE_0_1`, taken from this
  clone's git history with ``git archive`` and run with the installed packages), same flags.
  Skipped, and said so, when the history is not there (an installed wheel, a shallow clone).

Counted: env steps per second of wall time of the learning loop (the run's recorded
``train_wall_time_s``: ``model.learn``, without the start-up, evaluations or checkpoints,
which are switched off). Each route first makes one short untimed run (one rollout and its
update), so that numba's cache is filled before anything is timed (today's code compiles
its kernels at the first step, inside ``model.learn``; release 0.1 has none). The routes
take turns, ``--repeats`` rounds, and the best round of each counts, so that a busy machine
slows them alike. Printed: each route's env-steps/s and after / before (the issue's goal:
>= 5x; with ``--quick``, two rollouts a route, the ratio is indicative and no verdict is
given). A route whose run fails is reported as failed, and the others still run. The ratio
is the whole learning loop's, PPO's update included: today's settings take 160 gradient
steps per 4,096 env steps, 0.1's 320 per 2,048.

    python -m slass_lab.benchmarks.bench_training [--quick] [--repeats R]

``main(argv=None)`` is the entry point; it returns 0.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

from slass_env.argtypes import int_at_least

#: Release 0.1.0, the code before the batched env.
RELEASE_0_1 = "15dbc9580569edab617d1ad3e6a32d20c6147878"
#: The goal: end-to-end training at least this many times faster than before.
GOAL = 5.0
ROOT = Path(__file__).resolve().parents[2]
#: The command's flags on every route: K = 2 on the training filter, no evaluation or checkpoint.
COMMON = ["--num-robots", "2", "--num-robot-particles", "50", "--num-source-particles", "50",
          "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress"]  # fmt: skip
#: 0.1's route: one env in SB3's DummyVecEnv, 0.1's PPO rollout and minibatch (its epochs, 10, are today's too).
BEFORE_FLAGS = ["--vec-env", "dummy", "--num-envs", "1", "--n-steps", "2048", "--batch-size", "64"]


class RunFailed(RuntimeError):
    """A training run of a route exited with an error, timed out or left no readable record."""


def learn_steps_per_second(code: Path, flags: list[str], steps: int, timeout: float = 1800.0) -> float:
    """Env steps per second of ``python -m train.ppo_central`` run from ``code`` (its packages
    first on the path) for ``steps`` env steps: the run's recorded learning time.
    :class:`RunFailed` if the run fails."""
    argv = [sys.executable, "-m", "train.ppo_central", *COMMON, *flags, "--total-timesteps", str(steps)]
    env = {**os.environ, "PYTHONPATH": str(code), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as out:
        try:
            res = subprocess.run(
                [*argv, "--out", out], cwd=code, env=env, capture_output=True, text=True, timeout=timeout
            )
        except subprocess.TimeoutExpired as e:
            raise RunFailed(f"no result within {timeout:.0f} s") from e
        if res.returncode != 0:
            last = res.stderr.strip().splitlines()[-1:] or ["(no output)"]
            raise RunFailed(f"exit {res.returncode}: {last[0]}")
        try:
            (meta,) = Path(out).glob("*/metadata.json")
            return steps / float(json.loads(meta.read_text())["train_wall_time_s"])
        except (ValueError, KeyError, TypeError, OSError, ZeroDivisionError) as e:
            raise RunFailed(f"no readable run record ({e})") from e


def release_code(into: Path) -> Path | None:
    """Release 0.1's files extracted into ``into`` from this clone's history, or None without it."""
    try:
        data = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", RELEASE_0_1], capture_output=True, timeout=120
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if data.returncode != 0:
        return None
    tar = into / "release.tar"
    tar.write_bytes(data.stdout)
    safe: dict[str, Any] = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}  # Python 3.11.4 and later
    with tarfile.open(tar) as t:
        t.extractall(into / "release_0_1", **safe)
    return into / "release_0_1"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m slass_lab.benchmarks.bench_training", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--quick", action="store_true", help="fewer steps, one round, without the 0.1 release's run")
    p.add_argument("--repeats", type=int_at_least(1), default=None, help="rounds of the routes (default 2, quick 1)")
    args = p.parse_args(argv)
    try:
        import stable_baselines3  # noqa: F401  (slass train runs on it)
    except ImportError:
        print("\nEnd-to-end training: skipped (stable-baselines3 is not installed: pip install slass[rl])")
        return 0
    repeats = args.repeats or (1 if args.quick else 2)
    # about 15-20 s of learning each: the batched route takes ~7x the steps in the same time
    after_steps, before_steps = (8192, 4096) if args.quick else (65536, 8192)
    with tempfile.TemporaryDirectory() as tmp:
        # route: (code, flags, timed steps, untimed warm-up steps: one rollout and its update)
        routes = {"after": (ROOT, [], after_steps, 4096), "before, this code": (ROOT, BEFORE_FLAGS, before_steps, 2048)}
        release = None if args.quick else release_code(Path(tmp))
        if release is not None:
            routes["before, release 0.1"] = (release, [], before_steps, 2048)
        best: dict[str, float] = dict.fromkeys(routes, 0.0)
        failed: dict[str, str] = {}
        for name, (code, flags, _, warm) in routes.items():
            try:
                learn_steps_per_second(code, flags, warm)
            except RunFailed as e:
                failed[name] = str(e)
        for _ in range(repeats):
            for name, (code, flags, steps, _) in routes.items():
                if name not in failed:
                    try:
                        best[name] = max(best[name], learn_steps_per_second(code, flags, steps))
                    except RunFailed as e:
                        failed[name] = str(e)
    print("\nEnd-to-end training, `slass train ppo --num-robots 2` (K = 2, 50x50 particles), env steps per")
    print(
        f"second of the learning loop (best of {repeats} round(s), each route in a fresh process, after a warm-up run)"
    )
    print("| route | env-steps/s | after / route |")
    print("|---|---|---|")
    for name, rate in best.items():
        if name in failed:
            print(f"| {name} | failed: {failed[name]} | - |")
            continue
        ratio = best["after"] / rate if "after" not in failed else float("nan")
        verdict = "-" if name == "after" else f"{ratio:.1f}x"
        if name != "after" and not args.quick and "after" not in failed:
            verdict += f" (goal >= {GOAL:g}x: {'met' if ratio >= GOAL else 'NOT met'})"
        print(f"| {name} | {rate:,.0f} | {verdict} |")
    if args.quick:
        print("(--quick: two rollouts a route, an indicative ratio; `slass bench` measures the goal)")
    elif release is None:
        print("(release 0.1 not run: this clone has no git history of it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
