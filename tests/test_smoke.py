"""A smoke subset of the package's whole surface, quick enough to run on every install: the
CI job of the lowest allowed dependency versions runs this file and tests/test_info_contract.py.

One short episode each of the Gymnasium env, the PettingZoo env, the vector env, the paper's MI
controller and a shipped learned agent; each checked for what it must do, not only that it runs.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import policies
import slass_env
from policies.rollout import run_episode

NEAR = dict(robot_starts=((92.0, 100.0), (100.0, 92.0)), max_cycles=40)  # 8 m from the paper's source


def test_gym_env_reaches_the_source_heading_for_it():
    env = gym.make("SLASS-v0", num_robots=2, **NEAR)
    env.reset(seed=0)
    u, done = env.unwrapped, False
    while not done:
        d = u.true_source_position - u.true_robot_positions
        obs, r, term, trunc, info = env.step(d.ravel().astype(np.float32))
        assert env.observation_space.contains(obs)
        done = term or trunc
    assert term and info["is_success"] and info["cycle"] < 20


def test_parallel_env_agents_end_together():
    env = slass_env.parallel_env(num_robots=2, **NEAR)
    obs, _ = env.reset(seed=1)
    steps = 0
    while env.agents:
        pos, src = env.true_robot_positions, env.true_source_position
        obs, rew, terms, truncs, infos = env.step({a: src - pos[i] for i, a in enumerate(env.agents)})
        steps += 1
    assert all(terms.values()) and all(bool(i["success"]) for i in infos.values()) and steps < 20


def test_vector_env_equals_single_envs():
    kw = dict(num_robots=2, num_robot_particles=20, num_source_particles=20, max_cycles=8)
    venv = gym.make_vec("SLASS-v0", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make("SLASS-v0", **kw) for _ in range(2)]
    obs, _ = venv.reset(seed=3)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(obs[i], e.reset(seed=3 + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(8):
        a = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
        obs, r, *_ = venv.step(a)
        for i, e in enumerate(singles):
            o, ri, *_ = e.step(a[i])
            np.testing.assert_array_equal(obs[i], o)
            assert r[i] == ri


@pytest.mark.parametrize("name", ["mi", "learned"])
def test_a_policy_reaches_the_source(name):
    cfg = slass_env.SLASSConfig.paper(2, **NEAR)
    policy = policies.make(name, num_robots=2) if name == "learned" else policies.make(name)
    rec = run_episode(cfg, policy, seed=0)
    assert rec.success and rec.cycles < 30
