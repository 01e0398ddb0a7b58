"""The Gymnasium env, the PettingZoo parallel env and its AEC form run the same task.

Same config, seed and actions must give the same ground truth, the same belief, the
same rewards (the PettingZoo team reward is the Gymnasium reward), the same episode ends
and infos, and per-agent observations that are the matching slices of the centralised one.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from helpers import SMALL, assert_same

import slass_env


def global_slices(k):
    sizes = [
        ("robot_estimates", 2 * k),
        ("robot_std", 2 * k),
        ("source_relative", 2 * k),
        ("source_cov", 3),
        ("source_ranges", k),
        ("robot_ranges", k * (k - 1) // 2),
        ("stopped", k),
        ("time_left", 1),
    ]
    return _slices(sizes)


def agent_slices(k):
    o = k - 1
    sizes = [
        ("own_estimate", 2),
        ("own_std", 2),
        ("source_relative", 2),
        ("source_cov", 3),
        ("source_range", 1),
        ("robot_ranges", o),
        ("others_relative", 2 * o),
        ("stopped", k),
        ("time_left", 1),
    ]
    return _slices(sizes)


def _slices(sizes):
    out, i = {}, 0
    for name, n in sizes:
        out[name] = slice(i, i + n)
        i += n
    return out


def assert_observations_agree(k, g_obs, p_obs):
    """Each agent's observation is its view of the centralised one."""
    G, A = global_slices(k), agent_slices(k)
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    rr = g_obs[G["robot_ranges"]]
    for i in range(k):
        o = p_obs[f"robot_{i}"]
        others = [j for j in range(k) if j != i]
        two = slice(2 * i, 2 * i + 2)
        assert np.array_equal(o[A["own_estimate"]], g_obs[G["robot_estimates"]][two])
        assert np.array_equal(o[A["own_std"]], g_obs[G["robot_std"]][two])
        assert np.array_equal(o[A["source_relative"]], g_obs[G["source_relative"]][two])
        assert np.array_equal(o[A["source_cov"]], g_obs[G["source_cov"]])
        assert np.array_equal(o[A["source_range"]], g_obs[G["source_ranges"]][i : i + 1])
        mine = [rr[pairs.index((min(i, j), max(i, j)))] for j in others]
        assert np.array_equal(o[A["robot_ranges"]], np.array(mine, dtype=np.float32))
        est = g_obs[G["robot_estimates"]].reshape(k, 2).astype(np.float64)
        np.testing.assert_allclose(o[A["others_relative"]], (est[others] - est[i]).ravel(), atol=1e-6)
        stopped = g_obs[G["stopped"]]
        assert np.array_equal(o[A["stopped"]], stopped[[i] + others])
        assert np.array_equal(o[A["time_left"]], g_obs[G["time_left"]])


def assert_worlds_agree(g, p):
    """Ground truth and belief of the unwrapped Gymnasium env ``g`` and the parallel env ``p``."""
    assert np.array_equal(g.true_robot_positions, p.true_robot_positions)
    assert np.array_equal(g.true_source_position, p.true_source_position)
    for name in ("robot_estimate", "source_estimate"):
        for x, y in zip(getattr(g.belief, name)(), getattr(p.belief, name)()):
            assert np.array_equal(x, y), name
    assert np.array_equal(g.belief.robot_particles, p.belief.robot_particles)
    assert np.array_equal(g.belief.source_particles, p.belief.source_particles)
    assert np.array_equal(g.belief.log_source_weights, p.belief.log_source_weights)


def assert_infos_agree(k, g_info, p_infos):
    assert set(p_infos) == {f"robot_{i}" for i in range(k)}
    for i in range(k):
        info = dict(p_infos[f"robot_{i}"])
        assert info.pop("distance") == float(g_info["distances"][i])
        assert_same(g_info, info, f"info of robot_{i}")


@pytest.mark.parametrize("k,belief", [(1, "rbpf"), (2, "rbpf"), (3, "rbpf"), (2, "two_stage"), (3, "two_stage")])
def test_gym_and_parallel_envs_give_the_same_trajectory(k, belief):
    cfg = dict(num_robots=k, belief=belief, max_cycles=10, **SMALL)
    genv = gym.make("SLASS-v0", **cfg)
    penv = slass_env.parallel_env(**cfg)
    g, p = genv.unwrapped, penv
    rng = np.random.default_rng(k)
    episodes = ends = 0
    for seed in (2024, None, 99, None):
        g_obs, g_info = genv.reset(seed=seed)
        p_obs, p_infos = penv.reset(seed=seed)
        episodes += 1
        assert_worlds_agree(g, p)
        assert_observations_agree(k, g_obs, p_obs)
        assert_infos_agree(k, g_info, p_infos)
        for _ in range(12):
            a = rng.uniform(-1, 1, 2 * k).astype(np.float32)
            g_obs, g_r, g_term, g_trunc, g_info = genv.step(a)
            p_obs, p_r, p_term, p_trunc, p_infos = penv.step({f"robot_{i}": a[2 * i : 2 * i + 2] for i in range(k)})
            assert_worlds_agree(g, p)
            assert_observations_agree(k, g_obs, p_obs)
            assert_infos_agree(k, g_info, p_infos)
            assert set(p_r) == set(p_term) == set(p_trunc) == set(p.possible_agents)
            assert all(type(r) is float and r == g_r for r in p_r.values()), (p_r, g_r)
            assert all(t is g_term for t in p_term.values()) and all(t is g_trunc for t in p_trunc.values())
            if g_term or g_trunc:
                ends += 1
                assert p.agents == []
                break
            assert p.agents == p.possible_agents
    assert episodes == 4 and ends == 4


@pytest.mark.parametrize("k,belief", [(1, "rbpf"), (3, "rbpf"), (2, "two_stage")])
def test_gym_and_parallel_envs_agree_under_the_belief_stop_rule(k, belief):
    """stop_rule="belief": the same stops, stop probabilities and episode ends in both envs."""
    cfg = dict(num_robots=k, belief=belief, stop_rule="belief", stop_confidence=0.5, max_cycles=60, **SMALL)
    cfg["source_position"] = (20.0, 20.0)
    genv, penv = gym.make("SLASS-v0", **cfg), slass_env.parallel_env(**cfg)
    g = genv.unwrapped
    for seed in (4, 5):
        genv.reset(seed=seed)
        penv.reset(seed=seed)
        while True:
            d = g.true_source_position - g.true_robot_positions
            a = (d / 50.0).ravel().astype(np.float32)
            g_obs, g_r, g_term, g_trunc, g_info = genv.step(a)
            p_obs, p_r, p_term, p_trunc, p_infos = penv.step({f"robot_{i}": a[2 * i : 2 * i + 2] for i in range(k)})
            assert_worlds_agree(g, penv)
            assert_observations_agree(k, g_obs, p_obs)
            assert_infos_agree(k, g_info, p_infos)  # stop_probability included
            assert "stop_probability" in p_infos["robot_0"]
            assert all(r == g_r for r in p_r.values()) and all(t is g_term for t in p_term.values())
            if g_term or g_trunc:
                assert penv.agents == []
                break
        assert g_term, "the belief rule ended the episode"


@pytest.mark.parametrize("k", [2, 3])
def test_same_success_in_both_envs(k):
    starts = ((107.0, 100.0), (100.0, 108.0), (94.0, 95.0))[:k]
    cfg = dict(num_robots=k, robot_starts=starts, **SMALL)
    genv = gym.make("SLASS-v0", **cfg)
    penv = slass_env.parallel_env(**cfg)
    genv.reset(seed=5)
    penv.reset(seed=5)
    g = genv.unwrapped
    for _ in range(20):
        pos = g.true_robot_positions
        toward = (np.array([100.0, 100.0]) - pos) / np.linalg.norm(np.array([100.0, 100.0]) - pos, axis=1)[:, None]
        a = toward.astype(np.float32).ravel()
        _, g_r, g_term, g_trunc, g_info = genv.step(a)
        _, p_r, p_term, p_trunc, p_infos = penv.step({f"robot_{i}": a[2 * i : 2 * i + 2] for i in range(k)})
        assert_worlds_agree(g, penv)
        assert all(r == g_r for r in p_r.values())
        assert all(t is g_term for t in p_term.values())
        if g_term:
            break
    assert g_term and not g_trunc and g_info["success"] and penv.agents == []
    assert all(info["success"] for info in p_infos.values())
    assert g_r > 10.0 - 2.0  # the success bonus was paid on the last cycle


@pytest.mark.parametrize("k", [2, 3])
def test_aec_form_matches_the_parallel_env(k):
    cfg = dict(num_robots=k, max_cycles=6, **SMALL)
    aenv = slass_env.env(**cfg)
    penv = slass_env.parallel_env(**cfg)
    aenv.reset(seed=17)
    penv.reset(seed=17)
    rng = np.random.default_rng(0)
    cycles = 0
    while penv.agents:
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in penv.agents}
        for agent in list(aenv.agents):
            assert aenv.agent_selection == agent
            aenv.step(actions[agent])
        p_obs, p_r, p_term, p_trunc, p_infos = penv.step(actions)
        cycles += 1
        assert_worlds_agree(aenv.unwrapped, penv)
        for agent in penv.possible_agents:
            assert np.array_equal(aenv.observe(agent), p_obs[agent])
            assert aenv.rewards[agent] == p_r[agent]
            assert aenv.terminations[agent] is p_term[agent] and aenv.truncations[agent] is p_trunc[agent]
    assert cycles == 6
