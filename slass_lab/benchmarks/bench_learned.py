"""The learned agents' decision beside MI's, measured in one run as the trials record it.

For the paper's configurations (K = 1: 30x30, K = 2: 100x100, K = 3: 300x300) each policy
runs its own seeded episode of the Gymnasium env, and ``policy.act`` is timed as
``policies.run_episode`` times it: right after the env's step and ``Decision.from_env``
(the observation is the env's, the same for every policy, so it is not counted). Policies:
MI, the shipped learned agent (``policies.make("learned", num_robots=K)``, with its d_min
projection, on the compiled kernel :mod:`policies.learned.kernel`), that agent on its NumPy
reference (``kernel=False``) and the any-K agent (one per-robot network with the options
``recommended.json`` gives it at K = 5: projection and approach slots). They take turns in
blocks of cycles, so all four see the same machine load. Each K runs ``--repeats`` times
with new policies; printed: the median run's decision times, MI / learned and MI / any-K,
and every run's MI / learned.

    python -m slass_lab.benchmarks.bench_learned [--quick] [--cycles N] [--repeats R]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from policies import Decision, make
from policies.learned.names import recommended_agent
from slass_env import SLASSConfig
from slass_env.argtypes import int_at_least
from slass_env.envs.gym_env import SLASSEnv


def measure(k: int, cycles: int, block: int = 10, seed: int = 0) -> dict:
    """Median decision times (ms) at K = ``k`` of MI (``mi_ms``), the learned agent
    (``learned_ms``), on its NumPy path (``numpy_ms``), and the any-K agent (``any_k_ms``),
    ``cycles`` decisions each."""
    numpy_path = make("learned", num_robots=k, kernel=False)  # the NumPy forward pass, as before any kernel
    any_k = make("sb3", **recommended_agent(5))  # the shared per-robot agent, as recommended at K = 5
    policies = (
        ("mi", make("mi")),
        ("learned", make("learned", num_robots=k)),
        ("numpy", numpy_path),
        ("any_k", any_k),
    )
    runs: dict[str, dict[str, Any]] = {}
    for name, policy in policies:
        config = policy.episode_config(SLASSConfig.paper(k))
        env = SLASSEnv(config=config)
        obs, _ = env.reset(seed=seed)
        policy.act(Decision.from_env(env, obs))  # a first call loads numba's cache
        policy.reset(config, seed=seed)
        runs[name] = {"policy": policy, "env": env, "obs": obs, "times": [], "episodes": 0}
    while min(len(r["times"]) for r in runs.values()) < cycles:
        for r in runs.values():
            policy, env, obs = r["policy"], r["env"], r["obs"]
            for _ in range(block):
                d = Decision.from_env(env, obs)
                t0 = time.perf_counter()
                action = policy.act(d)
                r["times"].append(time.perf_counter() - t0)
                obs, _, term, trunc, _ = env.step(np.asarray(action, dtype=float).ravel())
                if term or trunc:
                    r["episodes"] += 1
                    obs, _ = env.reset(seed=seed + r["episodes"])
                    policy.reset(env.config, seed=seed + r["episodes"])
            r["obs"] = obs
    return {f"{name}_ms": float(np.median(r["times"][:cycles]) * 1e3) for name, r in runs.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_learned", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer cycles, one run")
    p.add_argument(
        "--cycles", type=int_at_least(1), default=None, help="decisions per policy and K (default 120, quick 30)"
    )
    p.add_argument(
        "--repeats", type=int_at_least(1), default=None, help="runs per K, each with new policies (default 3, quick 1)"
    )
    args = p.parse_args(argv)
    cycles = args.cycles or (30 if args.quick else 120)
    repeats = args.repeats or (1 if args.quick else 3)
    try:
        import stable_baselines3  # noqa: F401  (the learned agents' networks load through it)
    except ImportError:
        print("\nLearned vs MI decision: skipped (stable-baselines3 is not installed: pip install slass[rl])")
        return 0
    print(
        f"\nLearned vs MI decision (policy.act, each in its own episode, same run), medians over {cycles} cycles; "
        f"the run of the median MI / learned of {repeats}"
    )
    print(
        f"{'K':>2} {'MI ms':>8} {'learned us':>11} {'NumPy path us':>14} "
        f"{'MI / learned':>13} {'any-K us':>9} {'MI / any-K':>11}  MI / learned, every run"
    )
    for k in (1, 2, 3):
        runs = sorted((measure(k, cycles) for _ in range(repeats)), key=lambda m: m["mi_ms"] / m["learned_ms"])
        m = runs[len(runs) // 2]  # the median run (of an odd number; the upper middle of an even one)
        ratio = m["mi_ms"] / m["learned_ms"]
        every = " / ".join(f"{r['mi_ms'] / r['learned_ms']:.0f}x" for r in runs)
        print(
            f"{k:>2} {m['mi_ms']:>8.3f} {m['learned_ms'] * 1e3:>11.1f} "
            f"{m['numpy_ms'] * 1e3:>14.1f} {ratio:>12.0f}x "
            f"{m['any_k_ms'] * 1e3:>9.1f} {m['mi_ms'] / m['any_k_ms']:>10.0f}x  {every}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
