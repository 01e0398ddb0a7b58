"""Benchmark of the SLASS beliefs and environment.

Prints, for the paper's three configurations (K = 1: 30x30, K = 2: 100x100,
K = 3: 300x300 particles), the mean wall time of one predict + update cycle of
    * the fast :class:`slass_env.RBPF`,
    * the plain reference implementation :class:`slass_env.belief.reference.ReferenceRBPF`,
    * the two-stage benchmark filter :class:`slass_env.TwoStageFilter`,
on a realistic simulated episode (robots fanning out, then heading for the source), the
tracemalloc peak of the K = 3 filters, and the environment throughput (steps per second)
of ``gym.make("SLASS-v0", num_robots=K)`` under a policy that heads every robot to the
belief's source estimate.

Usage::

    python -m slass_lab.benchmarks.bench_filter [--quick] [--cycles N] [--repeats R] [--env-steps S]

``main(argv=None)`` is the entry point (``slass bench`` calls it); it returns 0.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from typing import cast

import numpy as np

from slass_env import RBPF, SLASSConfig, TwoStageFilter, World
from slass_env.argtypes import int_at_least
from slass_env.belief.reference import ReferenceRBPF

PAPER_K = (1, 2, 3)


def simulate_episode(cfg: SLASSConfig, seed: int, n_cycles: int, spread: int = 25) -> list:
    """A logged episode: ``[(None, z_src, z_rr), (c_1, z_src, z_rr), ...]``. The robots fan
    out for ``spread`` cycles, then head straight for the true source (stop rule applies)."""
    ss = np.random.SeedSequence(seed).spawn(2)
    world = World(cfg, np.random.default_rng(ss[0]), np.random.default_rng(ss[1]))
    k = cfg.num_robots
    ang = np.radians(np.linspace(80.0, 10.0, k)) if k > 1 else np.radians([45.0])
    fan = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    log: list[tuple] = [(None, *world.measure())]  # (controls, source ranges, robot ranges) per cycle
    for n in range(n_cycles):
        d = fan if n < spread else world.source_position - world.robot_positions
        c = world.controls_from_directions(d)
        world.move(c)
        log.append((c, *world.measure()))
    return log


def time_filter(cls, cfg: SLASSConfig, log: list, repeats: int) -> float:
    """Mean seconds per predict + update over the log (first update included), over repeats,
    after one untimed pass (the first pass of a process loads the compiled kernels)."""
    warm = cls(cfg, np.random.default_rng(repeats))
    for c, z_src, z_rr in log[:3]:
        if c is not None:
            warm.predict(c)
        warm.update(z_src, z_rr)
    per_cycle = []
    for r in range(repeats):
        f = cls(cfg, np.random.default_rng(r))
        t0 = time.perf_counter()
        for c, z_src, z_rr in log:
            if c is not None:
                f.predict(c)
            f.update(z_src, z_rr)
        per_cycle.append((time.perf_counter() - t0) / len(log))
    return float(np.mean(per_cycle))


def memory_peak(cls, cfg: SLASSConfig, log: list) -> float:
    """tracemalloc peak (MiB) of constructing ``cls`` and running a few cycles of ``log``."""
    tracemalloc.start()
    try:
        f = cls(cfg, np.random.default_rng(0))
        for c, z_src, z_rr in log[:4]:
            if c is not None:
                f.predict(c)
            f.update(z_src, z_rr)
            f.source_estimate()
            f.robot_estimate()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def env_steps_per_second(k: int, n_steps: int, seed: int = 0) -> tuple[float, int]:
    """Steps per second of ``gym.make("SLASS-v0", num_robots=k)`` (resets not timed)
    under the policy "every robot heads for the estimated source"; also the episode count."""
    import gymnasium as gym

    from slass_env.envs.gym_env import SLASSEnv

    env = gym.make("SLASS-v0", num_robots=k)
    env.reset(seed=seed)
    unwrapped = cast(SLASSEnv, env.unwrapped)
    belief = unwrapped.belief
    elapsed, episodes, done = 0.0, 1, 0
    while done < n_steps:
        belief = unwrapped.belief
        src, _ = belief.source_estimate()
        robots, _ = belief.robot_estimate()
        action = (src[None, :] - robots).astype(np.float32).ravel()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - t0
        done += 1
        if terminated or truncated:
            env.reset(seed=seed + episodes)
            episodes += 1
    env.close()
    return done / elapsed, episodes


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_filter", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer cycles and repetitions (a few seconds)")
    p.add_argument(
        "--cycles", type=int_at_least(1), default=None, help="cycles of the simulated episode (default 60, quick 15)"
    )
    p.add_argument(
        "--repeats", type=int_at_least(1), default=None, help="timed repetitions per filter (default 3, quick 1)"
    )
    p.add_argument("--env-steps", type=int, default=None, help="environment steps per K (default 300, quick 50)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    cycles = args.cycles if args.cycles is not None else (15 if args.quick else 60)
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)
    env_steps = args.env_steps if args.env_steps is not None else (50 if args.quick else 300)
    for name, v in (("--cycles", cycles), ("--repeats", repeats), ("--env-steps", env_steps)):
        if v < 1:
            p.error(f"{name} must be >= 1")

    t_start = time.perf_counter()
    print(
        f"SLASS filter benchmark: {cycles + 1} predict+update cycles of a simulated episode, "
        f"{repeats} repetition(s); times in ms per cycle"
    )
    header = f"{'K':>2} {'M_r x M_s':>10} | {'RBPF':>9} {'reference':>10} {'ref/RBPF':>9} | {'two-stage':>10}"
    print(header)
    print("-" * len(header))
    logs = {}
    for k in PAPER_K:
        cfg = SLASSConfig.paper(k)
        log = logs[k] = simulate_episode(cfg, args.seed, cycles)
        t_fast = time_filter(RBPF, cfg, log, repeats)
        t_ref = time_filter(ReferenceRBPF, cfg, log, repeats)
        t_two = time_filter(TwoStageFilter, cfg, log, repeats)
        dims = f"{cfg.num_robot_particles}x{cfg.num_source_particles}"
        print(
            f"{k:>2} {dims:>10} | {t_fast * 1e3:9.3f} {t_ref * 1e3:10.3f} {t_ref / t_fast:8.2f}x | {t_two * 1e3:10.3f}",
            flush=True,
        )

    cfg3 = SLASSConfig.paper(3)
    print()
    print("tracemalloc peak, K = 3 (300x300), construction + 4 cycles:")
    for name, cls in (("RBPF", RBPF), ("two-stage", TwoStageFilter), ("reference", ReferenceRBPF)):
        print(f"  {name:<10} {memory_peak(cls, cfg3, logs[3]):7.1f} MiB", flush=True)

    print()
    print(f'gym.make("SLASS-v0", num_robots=K), policy: head for the source estimate, {env_steps} steps')
    print(f"{'K':>2} | {'steps/s':>9} {'ms/step':>9} {'episodes':>9}")
    for k in PAPER_K:
        sps, episodes = env_steps_per_second(k, env_steps, seed=args.seed)
        print(f"{k:>2} | {sps:9.1f} {1e3 / sps:9.3f} {episodes:9d}", flush=True)
    print(f"\ntotal benchmark time {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
