"""``slass warmup``: compile every numba kernel into numba's cache now, not on first use.

The kernels are compiled with ``cache=True``: the first process on a machine (or in a
fresh venv, CI clone, Ray node) compiles each kernel on its first call, later processes
load it from the cache. ``slass warmup`` makes those first calls in one go, each on a
small problem: the env with either belief and either likelihood (its single and
vector forms), the MI decision and the learned agents' decisions, and prints how long
each took and where the cache is (see docs/performance.md, "Cold start").
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "warmup",
        help="compile every numba kernel into numba's cache now (the first env step and decision then load it)",
        description="Compile every numba kernel into numba's cache (NUMBA_CACHE_DIR if set, else the "
        "packages' __pycache__ if writable, else a per-user folder), printing the time of each part.",
    )
    p.set_defaults(handler=cmd_warmup)


def _env_steps(**config: Any) -> None:
    import gymnasium as gym

    import slass_env  # noqa: F401  (registers SLASS-v0)

    env = gym.make("SLASS-v0", num_robots=2, **config)
    env.reset(seed=0)
    for _ in range(2):
        env.step(env.action_space.sample())
    vec = gym.make_vec("SLASS-v0", num_envs=2, vectorization_mode="vector_entry_point", num_robots=2, **config)
    vec.reset(seed=0)
    for _ in range(2):
        vec.step(np.zeros(vec.action_space.shape, vec.action_space.dtype))


def _decision(name: str, **options: object) -> None:
    import gymnasium as gym

    import policies
    import slass_env  # noqa: F401
    from policies import Decision

    env = gym.make("SLASS-v0", num_robots=2)
    obs, _ = env.reset(seed=0)
    policies.make(name, **options).act(Decision.from_env(env, obs))


#: What is compiled, in order: (what, the calls that compile it).
PARTS: tuple[tuple[str, Callable[[], None]], ...] = (
    ("env, RBPF", lambda: _env_steps()),
    ("env, two-stage filter", lambda: _env_steps(belief="two_stage")),
    ("env, robust likelihood", lambda: _env_steps(likelihood="robust")),
    ("MI decision", lambda: _decision("mi")),
    ("learned decision", lambda: _decision("learned", num_robots=2)),
)


def warm_up(report: Callable[[str, float], None] | None = None) -> float:
    """Make every part's first calls (:data:`PARTS`); ``report(what, seconds)`` after each.
    Returns the total seconds."""
    start = time.perf_counter()
    for what, calls in PARTS:
        t = time.perf_counter()
        calls()
        if report is not None:
            report(what, time.perf_counter() - t)
    return time.perf_counter() - start


def cache_location() -> str:
    """Where numba keeps this installation's kernels (numba's rule, in its order)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return f"{os.environ['NUMBA_CACHE_DIR']} (NUMBA_CACHE_DIR)"
    import slass_env

    package = Path(slass_env.__file__).parent
    if os.access(package, os.W_OK):
        return f"__pycache__ beside each module of {package.parent} (the packages are writable)"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return f"{os.path.join(base, 'numba')} (the packages are read-only: numba's per-user cache)"


def cmd_warmup(args: argparse.Namespace) -> int:
    print(f"numba cache: {cache_location()}")
    total = warm_up(lambda what, s: print(f"  {what:24s} {s:6.1f} s", flush=True))
    print(f"  {'total':24s} {total:6.1f} s")
    return 0
