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
which are switched off). The routes take turns, ``--repeats`` rounds, and the best round of
each counts, so that a busy machine slows them alike. Printed: each route's env-steps/s
and after / before (the issue's goal: >= 5x).

    python -m benchmarks.bench_training [--quick] [--repeats R]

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

from slass_env.argtypes import int_at_least

#: Release 0.1.0, the code before the batched env.
RELEASE_0_1 = "15dbc9580569edab617d1ad3e6a32d20c6147878"
#: The goal: end-to-end training at least this many times faster than before.
GOAL = 5.0
ROOT = Path(__file__).resolve().parent.parent
#: The command's flags on every route: K = 2 on the training filter, no evaluation or checkpoint.
COMMON = ["--num-robots", "2", "--num-robot-particles", "50", "--num-source-particles", "50",
          "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress"]  # fmt: skip
#: 0.1's route: one env in SB3's DummyVecEnv, 0.1's PPO rollout and minibatch (its epochs, 10, are today's too).
BEFORE_FLAGS = ["--vec-env", "dummy", "--num-envs", "1", "--n-steps", "2048", "--batch-size", "64"]


def learn_steps_per_second(code: Path, flags: list[str], steps: int) -> float:
    """Env steps per second of ``python -m train.ppo_central`` run from ``code`` (its packages
    first on the path) for ``steps`` env steps: the run's recorded learning time."""
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "train.ppo_central", *COMMON, *flags, "--total-timesteps", str(steps)]
        env = {**os.environ, "PYTHONPATH": str(code), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        res = subprocess.run([*argv, "--out", out], cwd=code, env=env, capture_output=True, text=True, timeout=1800)
        if res.returncode != 0:
            raise RuntimeError(f"training run failed ({' '.join(argv[1:])}):\n{res.stderr[-2000:]}")
        (meta,) = Path(out).glob("*/metadata.json")
        return steps / float(json.loads(meta.read_text())["train_wall_time_s"])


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
    with tarfile.open(tar) as t:
        t.extractall(into / "release_0_1", filter="data")
    return into / "release_0_1"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_training", description=__doc__.split("\n\n")[0])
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
        routes = {"after": (ROOT, [], after_steps), "before, this code": (ROOT, BEFORE_FLAGS, before_steps)}
        release = None if args.quick else release_code(Path(tmp))
        if release is not None:
            routes["before, release 0.1"] = (release, [], before_steps)
        best = dict.fromkeys(routes, 0.0)
        for _ in range(repeats):
            for name, (code, flags, steps) in routes.items():
                best[name] = max(best[name], learn_steps_per_second(code, flags, steps))
    print("\nEnd-to-end training, `slass train ppo --num-robots 2` (K = 2, 50x50 particles), env steps per")
    print(f"second of the learning loop (best of {repeats} round(s), each route in a fresh process)")
    print("| route | env-steps/s | after / route |")
    print("|---|---|---|")
    for name, rate in best.items():
        ratio = best["after"] / rate
        met = "met" if ratio >= GOAL else "NOT met"
        verdict = "-" if name == "after" else f"{ratio:.1f}x (goal >= {GOAL:g}x: {met})"
        print(f"| {name} | {rate:,.0f} | {verdict} |")
    if release is None and not args.quick:
        print("(release 0.1 not run: this clone has no git history of it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
