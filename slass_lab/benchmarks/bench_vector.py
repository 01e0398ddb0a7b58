"""Benchmark of the batched vector env, measured side by side in one run.

Prints, for K = 1, 2, 3 at the training presets (30x30, 50x50, 60x60 particles) and
N = 1, 16, 64, 256 envs (and the goal's case, K = 2 at N = 64, five more times: the median
and range of its ratio, as one run on a shared machine varies by +-7 %), the env-steps per second of
    * ``gym.make_vec("SLASS-v0", vectorization_mode="vector_entry_point")`` (batched) and
    * ``gym.make_vec("SLASS-v0", vectorization_mode="sync")`` (N single envs),
on the same config, seeds and random actions, timed in alternating blocks (the best block
of each counts, so a busy machine slows both alike), and their ratio; the memory of the
batched env at N = 256, K = 2, 50x50 (tracemalloc peak and the process's peak RSS); the
first-call numba compile time (cold cache, in a fresh process) and the cached load; one
RBPF predict + update at the paper's K = 3 (300x300) against the plain reference filter;
and PettingZoo MPE2 ``simple_spread_v3`` (N = 3, continuous actions) single-env steps/s
when ``mpe2`` is installed (``pip install -e '.[bench]'``).

Usage::

    python -m slass_lab.benchmarks.bench_vector [--quick] [--steps S] [--repeats R] [--no-compile]

``main(argv=None)`` is the entry point; it returns 0.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import gymnasium as gym
import numpy as np
from threadpoolctl import threadpool_limits

import slass_env  # noqa: F401  (registers SLASS-v0)
from slass_env import RBPF, SLASSConfig
from slass_env.argtypes import int_at_least
from slass_env.belief.reference import ReferenceRBPF

from .bench_filter import simulate_episode, time_filter

#: The training presets: K -> (M_r, M_s).
PRESETS = {1: (30, 30), 2: (50, 50), 3: (60, 60)}
NUM_ENVS = (1, 16, 64, 256)
#: Repeated measurements of the goal's case (K = 2, 50x50, N = 64) in a full run.
HEADLINE_RUNS = 5


def make(mode: str, n: int, k: int, **kw: Any) -> gym.vector.VectorEnv:
    m_r, m_s = PRESETS[k]
    return gym.make_vec(
        "SLASS-v0",
        num_envs=n,
        vectorization_mode=mode,
        num_robots=k,
        num_robot_particles=m_r,
        num_source_particles=m_s,
        **kw,
    )


def env_steps_per_second(n: int, k: int, steps: int, repeats: int) -> tuple[float, float]:
    """(batched, sync) env-steps per second of CPU time: alternating blocks of ``steps``
    steps, the best block of each (CPU time of this process, one BLAS thread: other jobs
    on the machine do not count against either)."""
    envs = {mode: make(mode, n, k) for mode in ("vector_entry_point", "sync")}
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 2 * k)).astype(np.float32)
    for venv in envs.values():
        venv.reset(seed=0)
        venv.step(actions[0])  # warm-up: kernels loaded, caches filled
    best = dict.fromkeys(envs, np.inf)
    for _ in range(repeats):
        for mode, venv in envs.items():
            t0 = time.process_time()
            for a in actions:
                venv.step(a)
            best[mode] = min(best[mode], time.process_time() - t0)
    for venv in envs.values():
        venv.close()
    return n * steps / best["vector_entry_point"], n * steps / best["sync"]


_MEMORY = """
import resource, sys, tracemalloc
import gymnasium as gym, numpy as np, slass_env
n, k, m = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
tracemalloc.start()
venv = gym.make_vec("SLASS-v0", num_envs=n, vectorization_mode="vector_entry_point", num_robots=k,
                    num_robot_particles=m, num_source_particles=m)
venv.reset(seed=0)
for _ in range(5):
    venv.step(venv.action_space.sample())
try:  # this process's own peak (ru_maxrss would count the parent's pages at the fork, Linux keeps them across exec)
    peak = next(float(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
except (OSError, StopIteration):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(tracemalloc.get_traced_memory()[1] / 2**20, peak / 1024)
"""


def memory(n: int = 256, k: int = 2, particles: int = 50) -> tuple[float, float]:
    """(tracemalloc peak MiB, peak RSS MiB) of a fresh process that makes the batched env,
    resets it and steps it 5 times (the RSS includes Python, numpy, numba and gymnasium)."""
    args = [sys.executable, "-c", _MEMORY, str(n), str(k), str(particles)]
    traced, rss = subprocess.run(args, capture_output=True, text=True, check=True).stdout.split()[-2:]
    return float(traced), float(rss)


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import gymnasium as gym, numpy as np, slass_env
for belief in ("rbpf", "two_stage"):
    for n in (1, 16):
        v = gym.make_vec("SLASS-v0", num_envs=n, vectorization_mode="vector_entry_point", num_robots=2,
                         num_robot_particles=10, num_source_particles=10, belief=belief)
        v.reset(seed=0)
        v.step(np.zeros((n, 4), np.float32))
print(time.perf_counter() - t0)
"""


def first_call_seconds() -> tuple[float, float]:
    """(cold, cached) seconds of importing and first stepping both beliefs (N = 1 and 16) in a
    fresh process: with an empty numba cache (compilation), then with the one just written."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = [float(subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True,
                                    check=True, timeout=900).stdout.split()[-1]) for _ in range(2)]  # fmt: skip
    return out[0], out[1]


def rbpf_vs_reference(cycles: int, repeats: int) -> tuple[float, float]:
    """Seconds per predict + update at the paper's K = 3 (300x300): (RBPF, reference)."""
    cfg = SLASSConfig.paper(3)
    log = simulate_episode(cfg, seed=0, n_cycles=cycles)
    return time_filter(RBPF, cfg, log, repeats), time_filter(ReferenceRBPF, cfg, log, repeats)


def mpe2_steps_per_second(steps: int) -> float | None:
    """PettingZoo MPE2 simple_spread_v3 (N = 3 agents, continuous actions) steps/s, or None without mpe2."""
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        return None
    env = simple_spread_v3.parallel_env(N=3, continuous_actions=True)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step({a: rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents})
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m slass_lab.benchmarks.bench_vector", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--quick", action="store_true", help="fewer steps and repeats, N up to 64")
    p.add_argument("--steps", type=int_at_least(1), default=None, help="steps per timed block")
    p.add_argument("--repeats", type=int_at_least(1), default=None, help="timed blocks per env kind")
    p.add_argument("--no-compile", action="store_true", help="skip the two fresh-process compile measurements")
    args = p.parse_args(argv)
    steps = args.steps or (5 if args.quick else 40)
    repeats = args.repeats or (2 if args.quick else 4)
    sizes = NUM_ENVS[:3] if args.quick else NUM_ENVS

    threadpool_limits(1)
    if not args.no_compile:
        cold, cached = first_call_seconds()
        print(f"numba first call (import + first steps, both beliefs): {cold:.1f} s cold cache, {cached:.1f} s cached")
    print("\nenv-steps per CPU-second, batched (vector_entry_point) vs sync (N single envs), random actions")
    print("| K | particles | N | batched | sync | ratio |")
    print("|---|---|---|---|---|---|")
    for k in (1, 2, 3):
        for n in sizes:
            batched, sync = env_steps_per_second(n, k, steps, repeats)
            m_r, m_s = PRESETS[k]
            print(f"| {k} | {m_r}x{m_s} | {n} | {batched:,.0f} | {sync:,.0f} | {batched / sync:.1f}x |", flush=True)
    if not args.quick:  # the goal's case again, in fresh envs: its spread on this machine
        ratios = [np.divide(*env_steps_per_second(64, 2, steps, repeats)) for _ in range(HEADLINE_RUNS)]
        print(
            f"\nK = 2, 50x50, N = 64 (the goal: >= 10x), {HEADLINE_RUNS} more runs: median "
            f"{np.median(ratios):.1f}x, range {min(ratios):.1f}x - {max(ratios):.1f}x"
        )
        traced, rss = memory()
        print(
            f"\nmemory, batched N = 256, K = 2, 50x50: tracemalloc peak {traced:.0f} MiB, "
            f"process peak RSS {rss:.0f} MiB"
        )
    fast, ref = rbpf_vs_reference(cycles=4 if args.quick else 10, repeats=1 if args.quick else 2)
    print(f"\nRBPF predict + update, K = 3 (300x300): {fast * 1e3:.1f} ms vs reference {ref * 1e3:.1f} ms "
          f"({fast / ref:.2f}x the reference's time)")  # fmt: skip
    mpe = mpe2_steps_per_second(300 if args.quick else 2000)
    if mpe is None:
        print("MPE2 simple_spread_v3: not installed (pip install -e '.[bench]')")
    else:
        print(f"MPE2 simple_spread_v3 (N = 3 agents, continuous actions), one env: {mpe:,.0f} steps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
