"""Cold start: how long a new user waits, in fresh processes with an empty and a filled numba cache.

Each figure is the better of ``--runs`` fresh processes (default 2). A process times

* *first step*: ``import slass_env; gym.make("SLASS-v0", num_robots=2); reset; step``, from
  the start of the import;
* *first MI decision*: then ``import policies; policies.make("mi").act(...)`` on that
  env's first observation, from the end of the step;

first with an empty cache (``NUMBA_CACHE_DIR`` a fresh folder for every process, so numba
neither reads nor writes the cache in ``__pycache__``: it compiles every kernel it
calls), then with a cache filled by one untimed process before (what a second run on the
same machine finds). ``--warmup`` times the command ``slass warmup`` (every kernel compiled
into the cache) with an empty cache too.

Usage::

    python -m slass_lab.benchmarks.bench_cold_start [--runs R] [--warmup]

``main(argv=None)`` is the entry point; it returns 0. Nothing here is asserted: the
figures are printed, to compare with the goals (docs/performance.md, "Cold start").
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from slass_env.argtypes import int_at_least

#: One fresh process: prints "first_step SECONDS" and "first_decision SECONDS", wall and
#: CPU time (on a busy machine the CPU seconds are what an idle core would take).
_CHILD = """
import time
t0, c0 = time.perf_counter(), time.process_time()
import gymnasium as gym
import numpy as np
import slass_env
env = gym.make("SLASS-v0", num_robots=2)
obs, info = env.reset(seed=0)
env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
t1, c1 = time.perf_counter(), time.process_time()
import policies
from policies import Decision
policies.make("mi").act(Decision.from_env(env, obs))
t2, c2 = time.perf_counter(), time.process_time()
print("first_step", t1 - t0)
print("first_decision", t2 - t1)
print("first_step_cpu", c1 - c0)
print("first_decision_cpu", c2 - c1)
"""

#: Goals of issue 32 (seconds): empty cache, and import + make + reset + step with a filled one.
GOALS = {"first_step": 5.0, "first_decision": 5.0, "warm_first_step": 1.5}


def _run(code: str, cache: str) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=900)
    return {name: float(value) for name, value in (line.split() for line in out.stdout.splitlines() if line.strip())}


def cold(runs: int) -> dict[str, float]:
    """The best of ``runs`` fresh processes, each with an empty cache of its own."""
    best: dict[str, float] = {}
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as cache:
            for name, value in _run(_CHILD, cache).items():
                best[name] = min(best.get(name, value), value)
    return best


def warm(runs: int) -> dict[str, float]:
    """The best of ``runs`` fresh processes on a cache that one untimed process filled."""
    best: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache:
        _run(_CHILD, cache)
        for _ in range(runs):
            for name, value in _run(_CHILD, cache).items():
                best[name] = min(best.get(name, value), value)
    return best


def warmup_seconds() -> float:
    """Wall seconds of ``slass warmup`` in a fresh process with an empty cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "slass_lab.cli", "warmup"], env=env, capture_output=True, check=True, timeout=1800
        )
        return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_cold_start", description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int_at_least(1), default=2, help="fresh processes per figure (the best counts)")
    p.add_argument("--warmup", action="store_true", help="also time `slass warmup` with an empty cache")
    args = p.parse_args(argv)
    c, w = cold(args.runs), warm(args.runs)
    print(f"Cold start, the better of {args.runs} fresh processes (seconds; wall, then CPU):")
    print(f"  {'':30s} {'empty cache':>17s} {'filled cache':>17s}")
    for name, label in [
        ("first_step", "import + make + reset + step"),
        ("first_decision", "then the first MI decision"),
    ]:
        cells = [f"{d[name]:7.2f} ({d[name + '_cpu']:5.2f})" for d in (c, w)]
        print(f"  {label:30s} {cells[0]:>17s} {cells[1]:>17s}")
    print(
        f"  goals: first step <= {GOALS['first_step']:.0f} s and first MI decision <= {GOALS['first_decision']:.0f} s"
        f" with an empty cache, first step <= {GOALS['warm_first_step']} s with a filled one"
    )
    if args.warmup:
        print(f"  slass warmup, empty cache: {warmup_seconds():.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
