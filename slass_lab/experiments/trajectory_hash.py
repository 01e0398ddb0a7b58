"""A SHA-256 of a few seeded episodes: ground truth, ranges, beliefs, rewards, bit for bit.

Run it on two commits to check that a change left the default model untouched::

    python -m slass_lab.experiments.trajectory_hash            # one hash per route, then the total

Routes: the Gymnasium env (both beliefs, K = 1, 2, 3, seeking actions with noise), the
native vector env with autoreset, the PettingZoo parallel env, and two short MI episodes
(``policies.run_episode``). ``--config`` adds SLASSConfig fields as JSON (say, to hash an
NLOS run); the default is the paper's model.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from typing import Any

import gymnasium as gym
import numpy as np

import slass_env


def _feed(h, *arrays) -> None:
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())


def _actions(pos, src, rng):
    d = src - pos
    return (d / 50.0 + rng.normal(0, 0.3, d.shape)).astype(np.float32)


def gym_route(extra: dict) -> str:
    h = hashlib.sha256()
    for k, belief in [(1, "rbpf"), (2, "rbpf"), (3, "rbpf"), (2, "two_stage")]:
        cfg: dict[str, Any] = dict(
            num_robots=k, belief=belief, num_robot_particles=20, num_source_particles=15, max_cycles=40
        )
        env = gym.make("SLASS-v0", **{**cfg, **extra})
        u: Any = env.unwrapped  # a SLASSEnv
        rng = np.random.default_rng(k)
        for seed in (0, 1, 7):
            obs, _ = env.reset(seed=seed)
            _feed(h, obs, u.true_robot_positions, u.true_source_position)
            done = False
            while not done:
                a = _actions(u.true_robot_positions, u.true_source_position, rng).ravel()
                obs, r, term, trunc, info = env.step(a)
                done = term or trunc
                _feed(h, obs, [r], u.true_robot_positions, u.belief.robot_particles, u.belief.source_particles)
                _feed(h, u.belief.log_source_weights, info["source_error"])
    return h.hexdigest()


def vector_route(extra: dict) -> str:
    h = hashlib.sha256()
    cfg: dict[str, Any] = dict(num_robots=2, num_robot_particles=12, num_source_particles=10, max_cycles=14)
    cfg.update(source_position=(20.0, 20.0), stop_radius=8.0)
    venv = gym.make_vec("SLASS-v0", num_envs=3, vectorization_mode="vector_entry_point", **{**cfg, **extra})
    u: Any = venv.unwrapped  # a SLASSVectorEnv
    obs, _ = venv.reset(seed=3)
    rng = np.random.default_rng(0)
    _feed(h, obs)
    for _ in range(40):
        a = _actions(u.true_robot_positions, u.true_source_position[:, None, :], rng).reshape(3, -1)
        obs, r, term, trunc, info = venv.step(a)
        _feed(h, obs, r, term, trunc, info["source_error"], u.true_robot_positions)
    return h.hexdigest()


def pettingzoo_route(extra: dict) -> str:
    h = hashlib.sha256()
    cfg = dict(num_robots=3, num_robot_particles=12, num_source_particles=10, max_cycles=20)
    penv = slass_env.parallel_env(**{**cfg, **extra})
    rng = np.random.default_rng(5)
    for seed in (11, 12):
        obs, _ = penv.reset(seed=seed)
        while penv.agents:
            a = _actions(penv.true_robot_positions, penv.true_source_position, rng)
            obs, r, term, trunc, infos = penv.step({f"robot_{i}": a[i] for i in range(3)})
            for name in sorted(obs):
                _feed(h, obs[name], [r[name]])
            _feed(h, penv.true_robot_positions, penv.belief.source_particles)
    return h.hexdigest()


def mi_route(extra: dict) -> str:
    from policies import make
    from policies.rollout import run_episode

    h = hashlib.sha256()
    for belief, policy in (("rbpf", "mi"), ("two_stage", "two-stage")):
        cfg = slass_env.SLASSConfig.paper(2, max_cycles=25, belief=belief, **extra)
        rec = run_episode(cfg, make(policy), seed=42)
        _feed(h, np.stack(rec.true_positions), np.stack(rec.source_estimates), rec.rewards, rec.source_error)
    return h.hexdigest()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="{}", help="extra SLASSConfig fields as JSON")
    args = ap.parse_args(argv)
    try:
        extra = json.loads(args.config)
    except ValueError as e:
        ap.error(f"--config: not JSON ({e})")
    if not isinstance(extra, dict):
        ap.error(f"--config: a JSON object of SLASSConfig fields, got {args.config!r}")
    total = hashlib.sha256()
    for name, route in (("gym", gym_route), ("vector", vector_route), ("pettingzoo", pettingzoo_route)):
        d = route(extra)
        total.update(d.encode())
        print(f"{name:11s} {d}")
    d = mi_route(extra)
    total.update(d.encode())
    print(f"{'mi':11s} {d}")
    print(f"{'total':11s} {total.hexdigest()}")


if __name__ == "__main__":
    main()
