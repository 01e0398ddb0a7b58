"""Memory over a long run: 1e5 random steps of ``SLASS-v0`` without growth.

Steps the environment (K = 2 by default, small particle counts so that the run takes a
minute or two) under uniformly random actions, resetting at every episode end, and prints
at regular intervals the resident set size (``/proc/self/statm``), the number of objects
tracked by the garbage collector and, with ``--tracemalloc``, the memory traced by
:mod:`tracemalloc` (current and peak; about five times slower). The first interval is the
warm-up; the growth reported is from its end to the last sample. Random headings never
reach the source, so with ``--interval`` a multiple of ``--max-cycles`` every sample is
taken at an episode boundary (the per-episode trail is empty there).

Usage::

    python -m slass_lab.benchmarks.bench_memory                  # 1e5 steps, RSS and GC objects
    python -m slass_lab.benchmarks.bench_memory --tracemalloc    # also tracemalloc (slow)
    python -m slass_lab.benchmarks.bench_memory --quick          # 1e4 steps with tracemalloc
    python -m slass_lab.benchmarks.bench_memory --env parallel   # the PettingZoo parallel env

Exit code 0 when the RSS growth after the warm-up is below ``--max-growth-mb`` (and the
traced growth below a tenth of it), 1 otherwise. ``main(argv=None)`` is the entry point.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from slass_env import SLASSConfig
from slass_env.argtypes import int_at_least

MB = 2.0**20


def rss_bytes() -> int:
    """Resident set size of this process (Linux ``/proc``; ``ru_maxrss`` elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def make_stepper(kind: str, config: SLASSConfig, seed: int) -> tuple[Any, Callable[[], None]]:
    """``(env, step)``: the env and a function ``step()`` doing one random env step (and the
    reset at an episode end)."""
    rng = np.random.default_rng(seed + 1)
    if kind == "gym":
        from slass_env.envs.gym_env import SLASSEnv

        env: Any = SLASSEnv(config=config)
        env.reset(seed=seed)
        n = env.action_space.shape[0]

        def step() -> None:
            *_, term, trunc, _info = env.step(rng.uniform(-1.0, 1.0, n).astype(np.float32))
            if term or trunc:
                env.reset()
    else:
        from slass_env.envs.pz_env import SLASSParallelEnv

        env = SLASSParallelEnv(config=config)
        env.reset(seed=seed)

        def step() -> None:
            env.step({a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents})
            if not env.agents:
                env.reset()

    return env, step


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_memory", description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int_at_least(1), default=None, help="env steps (default 100000, quick 10000)")
    p.add_argument("--interval", type=int, default=None, help="steps between samples (default 10000, quick 1000)")
    p.add_argument("--robots", type=int, default=2, help="K (default 2)")
    p.add_argument("--particles", type=int, default=8, help="M_r = M_s of the filter (default 8)")
    p.add_argument("--max-cycles", type=int, default=500, help="episode length (default 500)")
    p.add_argument("--belief", choices=["rbpf", "two_stage"], default="rbpf")
    p.add_argument("--env", choices=["gym", "parallel"], default="gym", help="SLASS-v0 (gym) or the PettingZoo env")
    p.add_argument("--tracemalloc", action="store_true", help="also trace Python allocations (about 5x slower)")
    p.add_argument("--quick", action="store_true", help="1e4 steps, samples every 1000, with tracemalloc")
    p.add_argument("--max-growth-mb", type=float, default=5.0, help="RSS growth allowed after the warm-up (MB)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    steps = args.steps if args.steps is not None else (10_000 if args.quick else 100_000)
    interval = args.interval if args.interval is not None else (1_000 if args.quick else 10_000)
    trace = args.tracemalloc or args.quick
    for name, v in (
        ("--steps", steps),
        ("--interval", interval),
        ("--robots", args.robots),
        ("--particles", args.particles),
        ("--max-cycles", args.max_cycles),
    ):
        if v < 1:
            p.error(f"{name} must be >= 1, got {v}")
    if interval > steps:
        p.error(f"--interval ({interval}) must not exceed --steps ({steps})")
    if not args.max_growth_mb > 0:
        p.error(f"--max-growth-mb must be > 0, got {args.max_growth_mb}")

    config = SLASSConfig(
        num_robots=args.robots,
        num_robot_particles=args.particles,
        num_source_particles=args.particles,
        max_cycles=args.max_cycles,
        belief=args.belief,
    )
    env, step = make_stepper(args.env, config, args.seed)
    print(
        f"SLASS memory benchmark: {steps} random steps of the {args.env} env, K = {args.robots}, "
        f"{args.particles} x {args.particles} particles ({args.belief}), episodes of {args.max_cycles} cycles; "
        f"tracemalloc {'on' if trace else 'off'}"
    )
    header = f"{'steps':>8} {'time s':>8} {'steps/s':>8} {'RSS MB':>8} {'dRSS MB':>8} {'GC objs':>8} {'dobjs':>7}" + (
        f" {'traced MB':>10} {'dtraced KB':>11} {'peak MB':>8}" if trace else ""
    )
    print(header)
    print("-" * len(header))
    gc.collect()
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    base: tuple[int, int, int] = None  # type: ignore[assignment]  # the first interval's, below
    samples = []
    done = 0
    while done < steps:
        n = min(interval, steps - done)
        t1 = time.perf_counter()
        for _ in range(n):
            step()
        rate = n / (time.perf_counter() - t1)
        done += n
        gc.collect()
        rss, objs = rss_bytes(), len(gc.get_objects())
        cur, peak = tracemalloc.get_traced_memory() if trace else (0, 0)
        if base is None:  # the end of the first interval is the baseline
            base = (rss, objs, cur)
        s = {"steps": done, "rss": rss, "objs": objs, "traced": cur, "peak": peak}
        samples.append(s)
        line = (
            f"{done:>8} {time.perf_counter() - t0:>8.1f} {rate:>8.0f} {rss / MB:>8.2f} {(rss - base[0]) / MB:>+8.2f} "
            f"{objs:>8} {objs - base[1]:>+7}"
        )
        if trace:
            line += f" {cur / MB:>10.3f} {(cur - base[2]) / 1024:>+11.1f} {peak / MB:>8.3f}"
        print(line, flush=True)
    if trace:
        tracemalloc.stop()
    env.close()

    last = samples[-1]
    d_rss, d_objs, d_traced = last["rss"] - base[0], last["objs"] - base[1], last["traced"] - base[2]
    span = last["steps"] - samples[0]["steps"]
    mid = samples[len(samples) // 2]
    half = max(last["steps"] - mid["steps"], 1)
    print()
    print(
        f"growth after the warm-up ({samples[0]['steps']} steps) over {span} steps: RSS {d_rss / MB:+.2f} MB, "
        f"GC objects {d_objs:+d}" + (f", traced {d_traced / 1024:+.1f} KB" if trace else "")
    )
    print(
        f"rate over the second half ({mid['steps']} -> {last['steps']}): RSS "
        f"{(last['rss'] - mid['rss']) / half * 1e4 / 1024:+.1f} KB per 1e4 steps"
        + (f", traced {(last['traced'] - mid['traced']) / half * 1e4 / 1024:+.2f} KB per 1e4 steps" if trace else "")
    )
    ok = d_rss < args.max_growth_mb * MB and (not trace or d_traced < args.max_growth_mb * MB / 10)
    print(
        f"{'OK' if ok else 'GROWTH'}: limit {args.max_growth_mb:g} MB RSS"
        + (f", {args.max_growth_mb * 1024 / 10:g} KB traced" if trace else "")
        + f"; wall {time.perf_counter() - t0:.0f} s"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
