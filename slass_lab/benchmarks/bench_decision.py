"""One control decision of the scripted policies beside one RBPF update, measured in the same run.

For the paper's configurations (K = 1: 30x30, K = 2: 100x100, K = 3: 300x300) an episode of
the Gymnasium env runs under the MI policy; on every cycle the policy's decision and the
env's belief update (predict + update) are timed, one after the other, so both see the
same machine load. Printed: medians, their ratio (issue targets: decision <= 2x update at
K = 3, <= 3x at K = 1, 2), the tracemalloc peak of one decision, and the numba compile
time of the MI kernels (in a subprocess with an empty cache; later processes load the
compiled kernels from numba's cache, the "first call" column). The two-stage policy on its
own belief and flocking are timed the same way.

    python -m slass_lab.benchmarks.bench_decision [--quick] [--cycles N] [--no-compile]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np

from policies import Decision, make
from slass_env import SLASSConfig
from slass_env.argtypes import int_at_least
from slass_env.envs.gym_env import SLASSEnv

#: One MI decision at K = 3, run by a fresh interpreter (compiles or loads every MI kernel).
_FIRST_DECISION = """
import time
t0 = time.perf_counter()
import numpy as np
from policies import Decision, make
from slass_env import SLASSConfig
from slass_env.envs.gym_env import SLASSEnv
t1 = time.perf_counter()
config = SLASSConfig.paper(3)
env = SLASSEnv(config=config)
obs, _ = env.reset(seed=0)
policy = make("mi")
policy.reset(config, seed=0)
t2 = time.perf_counter()
policy.act(Decision.from_env(env, obs))
print(time.perf_counter() - t2)
"""


def first_decision_seconds(empty_cache: bool) -> float:
    """Wall time of the first MI decision (K = 3) of a fresh process; with ``empty_cache`` numba compiles."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if empty_cache:
            env["NUMBA_CACHE_DIR"] = cache
        out = subprocess.run(
            [sys.executable, "-c", _FIRST_DECISION], env=env, capture_output=True, text=True, check=True, timeout=900
        )
    return float(out.stdout.strip().splitlines()[-1])


def measure(policy_name: str, k: int, cycles: int, seed: int = 0) -> dict:
    policy = make(policy_name)
    config = policy.episode_config(SLASSConfig.paper(k))
    env = SLASSEnv(config=config)
    obs, _ = env.reset(seed=seed)
    policy.reset(config, seed=seed)
    belief = env.core.batch.belief  # the filter the env steps (its N = 1 batch)
    decide, update = [], []
    real_update, real_predict = belief._update, belief._predict

    def timed(fn):
        def wrapper(*a, **kw):
            t0 = time.perf_counter()
            fn(*a, **kw)
            update.append(time.perf_counter() - t0)

        return wrapper

    belief._update, belief._predict = timed(real_update), timed(real_predict)
    peak = 0.0
    for n in range(cycles):
        d = Decision.from_env(env, obs)
        if n == 1:  # one decision under tracemalloc (slower, so not in the timings)
            tracemalloc.start()
            policy.act(d)
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
        t0 = time.perf_counter()
        action = policy.act(d)
        decide.append(time.perf_counter() - t0)
        obs, _, term, trunc, _ = env.step(np.asarray(action).ravel())
        if term or trunc:
            break
    # update holds predict and update times in turn: pair them into one cycle
    if len(update) < 2:
        raise RuntimeError("the env's filter steps were not timed")
    cycle_times = np.add(update[0::2][: len(update) // 2], update[1::2][: len(update) // 2])
    return {
        "decision_ms": float(np.median(decide) * 1e3),
        "update_ms": float(np.median(cycle_times) * 1e3),
        "peak_mb": peak,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_decision", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer cycles")
    p.add_argument("--cycles", type=int_at_least(1), default=None, help="cycles per measurement (default 60, quick 15)")
    p.add_argument("--no-compile", action="store_true", help="skip the two fresh-process measurements")
    args = p.parse_args(argv)
    cycles = args.cycles or (15 if args.quick else 60)
    if not args.no_compile:
        cold, warm = first_decision_seconds(empty_cache=True), first_decision_seconds(empty_cache=False)
        print(f"First MI decision (K = 3) of a fresh process: {cold:.2f} s with an empty numba cache (JIT compile)")
        print(f"                                              {warm:.2f} s with the kernels in numba's cache")
    print(f"\nControl decision vs RBPF predict+update, same run, medians over {cycles} cycles (paper configs)")
    print(f"{'policy':<10} {'K':>2} {'update ms':>10} {'decision ms':>12} {'ratio':>7} {'decision peak MB':>17}")
    for name, ks in (("mi", (1, 2, 3)), ("two-stage", (2,)), ("flocking", (2,))):
        for k in ks:
            m = measure(name, k, cycles)
            print(
                f"{name:<10} {k:>2} {m['update_ms']:>10.2f} {m['decision_ms']:>12.2f} "
                f"{m['decision_ms'] / m['update_ms']:>6.2f}x {m['peak_mb']:>17.1f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
