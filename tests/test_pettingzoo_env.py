"""The PettingZoo environments ``slass_env.parallel_env`` and ``slass_env.env`` (AEC).

PettingZoo's API, seed and render tests, per-agent spaces and observation layout,
types, stopped robots staying in ``agents``, determinism, action validation, pickling,
rendering and the SuperSuit vector-env route used for shared-parameter training.
"""

from __future__ import annotations

import copy
import pickle
import re

import numpy as np
import pytest
from helpers import KS, SMALL, assert_same
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test

import slass_env
from slass_env import SLASSConfig

CENTRE, L = 75.0, 75.0
D = float(np.hypot(150.0, 150.0))


def par(k=2, render_mode=None, **kw):
    return slass_env.parallel_env(render_mode=render_mode, num_robots=k, **{**SMALL, **kw})


def aec(k=2, render_mode=None, **kw):
    return slass_env.env(render_mode=render_mode, num_robots=k, **{**SMALL, **kw})


def agent_obs_dim(k):
    """The sum of the block sizes of the documented table."""
    return sum(size for _, size, _, _ in agent_blocks(k))


def documented_size(cls, k):
    """Evaluate the size formula of the docstring's ``Box(low, high, (<formula>,), float32)``."""
    m = re.search(r"Box\(low, high, \((.+?),\), float32\)", cls.__doc__)
    assert m, "no observation-space size formula in the docstring"
    expr = re.sub(r"(?<=[0-9K)])\s*(?=[K(])", "*", m.group(1))
    return eval(expr, {"__builtins__": {}}, {"K": k})


def agent_blocks(k):
    """(name, size, low, high) of an agent's observation, from the SLASSParallelEnv docstring."""
    o = k - 1
    return [
        ("own_estimate", 2, -2, 2),
        ("own_std", 2, 0, 1),
        ("source_relative", 2, -3, 3),
        ("source_cov", 3, -1, 1),
        ("source_range", 1, -1, 2),
        ("robot_ranges", o, -1, 2),
        ("others_relative", 2 * o, -3, 3),
        ("stopped", k, 0, 1),
        ("time_left", 1, 0, 1),
    ]


def block_slices(k):
    out, i = {}, 0
    for name, size, _, _ in agent_blocks(k):
        out[name] = slice(i, i + size)
        i += size
    return out


def random_actions(env, rng):
    return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}


def run_plan(env, plan, action_seed=0):
    rng = np.random.default_rng(action_seed)
    records = []
    for seed, steps in plan:
        obs, infos = env.reset(seed=seed)
        records.append(("reset", obs, infos, list(env.agents)))
        for _ in range(steps):
            out = env.step(random_actions(env, rng))
            records.append(("step",) + tuple(out) + (list(env.agents),))
            if not env.agents:
                break
    return records


def snapshot(e):
    core, w, b = e.core, e.core.world, e.core.belief
    return {
        "robot_positions": w.robot_positions.copy(),
        "stopped": w.stopped.copy(),
        "cycle": w.cycle,
        "meas_rng": copy.deepcopy(w.measurement_rng.bit_generator.state),
        "motion_rng": copy.deepcopy(w.motion_rng.bit_generator.state),
        "filter_rng": copy.deepcopy(b.rng.bit_generator.state),
        "env_rng": copy.deepcopy(e.np_random.bit_generator.state),
        "robot_particles": np.array(b.robot_particles),
        "source_particles": np.array(b.source_particles),
        "log_robot_weights": b.log_robot_weights.copy(),
        "log_source_weights": b.log_source_weights.copy(),
        "source_ranges": np.array(core.source_ranges),
        "robot_ranges": np.array(core.robot_ranges),
        "n_trails": len(core.trails),
        "violations_total": core.violations_total,
        "health": b.health.as_dict(),
        "agents": list(e.agents),
    }


def test_unknown_reset_option_is_named_in_a_warning_and_ignored():
    env = par(2, max_cycles=5)
    with pytest.warns(UserWarning, match="source_positon"):
        env.reset(seed=0, options={"source_positon": (50.0, 50.0)})
    np.testing.assert_array_equal(env.true_source_position, [100.0, 100.0])


# ---------------------------------------------------------------------------- PettingZoo's own tests
@pytest.mark.parametrize("k", KS)
def test_parallel_api_test(k, no_warnings):
    parallel_api_test(par(k, max_cycles=30), num_cycles=60)


@pytest.mark.parametrize("k", KS)
def test_aec_api_test(k, no_warnings):
    api_test(aec(k, max_cycles=30), num_cycles=60)


def test_api_tests_with_more_robots_than_the_paper(no_warnings):
    parallel_api_test(par(5, max_cycles=20), num_cycles=30)
    api_test(aec(5, max_cycles=20), num_cycles=30)


@pytest.mark.parametrize("k", KS)
def test_render_test(k, no_warnings):
    render_test(lambda render_mode=None: slass_env.env(render_mode=render_mode, num_robots=k, max_cycles=20, **SMALL))


@pytest.mark.parametrize("k", KS)
def test_parallel_seed_test(k, no_warnings):
    parallel_seed_test(lambda: par(k, max_cycles=15), num_cycles=30)


@pytest.mark.parametrize("k", KS)
def test_aec_seed_test(k, no_warnings):
    seed_test(lambda: aec(k, max_cycles=15), num_cycles=30)


# ---------------------------------------------------------------------------- spaces, observations
@pytest.mark.parametrize("k", KS)
def test_spaces_match_documentation_and_are_cached(k):
    env = par(k)
    assert env.possible_agents == [f"robot_{i}" for i in range(k)]
    assert env.agents == []
    low = np.concatenate([np.full(s, lo, np.float32) for _, s, lo, _ in agent_blocks(k)])
    high = np.concatenate([np.full(s, hi, np.float32) for _, s, _, hi in agent_blocks(k)])
    for a in env.possible_agents:
        osp, asp = env.observation_space(a), env.action_space(a)
        assert osp is env.observation_space(a) and asp is env.action_space(a)
        assert osp.shape == (agent_obs_dim(k),) and osp.dtype == np.float32
        assert np.array_equal(osp.low, low) and np.array_equal(osp.high, high)
        assert asp.shape == (2,) and asp.dtype == np.float32
        assert np.all(asp.low == -1) and np.all(asp.high == 1)
    a_env = aec(k)
    assert a_env.observation_space("robot_0") is a_env.observation_space("robot_0")
    assert a_env.action_space("robot_0") is a_env.action_space("robot_0")


@pytest.mark.parametrize("k", KS)
def test_docstring_size_formula_matches_its_table_and_the_space(k):
    assert par(k).observation_space("robot_0").shape == (agent_obs_dim(k),)
    assert documented_size(slass_env.SLASSParallelEnv, k) == agent_obs_dim(k)


@pytest.mark.parametrize("k", [2, 3])
def test_first_observations_read_the_belief(k):
    env = par(k)
    obs, _ = env.reset(seed=5)
    s = block_slices(k)
    starts = env.config.starts_array
    r_mean, _ = env.belief.robot_estimate()
    rr = np.zeros((k, k))
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    for n, (i, j) in enumerate(pairs):
        rr[i, j] = rr[j, i] = env.core.robot_ranges[n]
    for i, a in enumerate(env.possible_agents):
        o = obs[a]
        others = [j for j in range(k) if j != i]
        np.testing.assert_allclose(o[s["own_estimate"]], (starts[i] - CENTRE) / L, atol=1e-6)
        np.testing.assert_allclose(o[s["own_std"]], 0.0, atol=1e-6)
        np.testing.assert_allclose(o[s["source_range"]], env.core.source_ranges[i] / D, atol=1e-6)
        np.testing.assert_allclose(o[s["robot_ranges"]], rr[i, others] / D, atol=1e-6)
        np.testing.assert_allclose(o[s["others_relative"]], ((r_mean[others] - r_mean[i]) / L).ravel(), atol=1e-6)
        assert np.all(o[s["stopped"]] == 0.0) and o[s["time_left"]][0] == 1.0


@pytest.mark.parametrize("k", KS)
def test_random_rollouts_types_spaces_and_no_shared_memory(k):
    env = par(k, max_cycles=25)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(10 * k + i)
    obs, infos = env.reset(seed=k)
    steps = 0
    for episode in range(2):
        if episode:
            obs, infos = env.reset()
        assert env.agents == env.possible_agents
        for a in env.agents:
            assert obs[a].dtype == np.float32 and env.observation_space(a).contains(obs[a])
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            new_obs, rewards, terms, truncs, infos = env.step(actions)
            steps += 1
            for d in (new_obs, rewards, terms, truncs, infos):
                assert set(d) == set(env.possible_agents)
            internals = [
                env.belief.robot_particles,
                env.belief.source_particles,
                env.belief.log_robot_weights,
                env.belief.log_source_weights,
                env.core.world.robot_positions,
                env.core.world.stopped,
                np.asarray(env.core.source_ranges),
                np.asarray(env.core.robot_ranges),
            ]
            for a in env.possible_agents:
                o = new_obs[a]
                assert isinstance(o, np.ndarray) and o.dtype == np.float32
                assert env.observation_space(a).contains(o), (a, o)
                assert type(rewards[a]) is float and np.isfinite(rewards[a])
                assert type(terms[a]) is bool and type(truncs[a]) is bool
                assert not np.shares_memory(o, obs[a])
                for b in env.possible_agents:
                    if b != a:
                        assert not np.shares_memory(o, new_obs[b])
                        assert not np.shares_memory(infos[a]["distances"], infos[b]["distances"])
                for arr in internals:
                    assert not np.shares_memory(o, arr)
                    for key in ("distances", "robot_errors", "stopped"):
                        assert not np.shares_memory(infos[a][key], arr)
            obs = new_obs
    assert steps == 50


@pytest.mark.parametrize("k", KS)
def test_infos_per_agent(k):
    env = par(k)
    _, infos = env.reset(seed=4)
    for _ in range(3):
        infos = env.step({a: np.array([1.0, 1.0], np.float32) for a in env.agents})[4]
    pos, src = env.true_robot_positions, env.true_source_position
    for i, a in enumerate(env.possible_agents):
        info = infos[a]
        assert {
            "cycle",
            "distances",
            "source_error",
            "robot_errors",
            "min_separation",
            "separation_violations",
            "separation_violations_total",
            "stopped",
            "success",
            "filter_gated_ranges",
            "is_success",
            "distance",
        } <= set(info)
        assert info["cycle"] == 3 and info["distances"].shape == (k,) and info["stopped"].shape == (k,)
        np.testing.assert_allclose(info["distances"], np.linalg.norm(pos - src, axis=1), rtol=1e-12)
        assert type(info["distance"]) is np.float64 and info["distance"] == info["distances"][i]
        s_mean, _ = env.belief.source_estimate()
        assert info["source_error"] == pytest.approx(np.linalg.norm(s_mean - src), rel=1e-12)
        assert (info["min_separation"] == float("inf")) == (k == 1)
        assert info["success"].shape == () and info["success"].dtype == bool


def test_agent_infos_share_no_mutable_objects():
    """Each agent gets its own info dict: mutating one (e.g. in a wrapper) leaves the others alone."""
    env = par(3)
    _, infos = env.reset(seed=0)
    a, b = infos["robot_0"], infos["robot_1"]
    assert a is not b
    for key in a:
        if key in b and isinstance(a[key], (dict, list, np.ndarray)):
            assert a[key] is not b[key], key


@pytest.mark.parametrize("k", KS)
def test_ground_truth_views_are_read_only_copies(k):
    env = par(k)
    env.reset(seed=0)
    pos, src = env.true_robot_positions, env.true_source_position
    assert pos.shape == (k, 2) and src.shape == (2,)
    assert np.array_equal(pos, env.config.starts_array) and np.array_equal(src, [100.0, 100.0])
    with pytest.raises(ValueError):
        pos[0, 0] = 3.0
    with pytest.raises(ValueError):
        src[1] = 3.0
    assert not np.shares_memory(pos, env.core.world.robot_positions)
    assert isinstance(env.belief, slass_env.RBPF) and env.belief is env.core.belief


def test_config_argument_and_validation():
    cfg = SLASSConfig(num_robots=3, **SMALL)
    env = slass_env.parallel_env(config=cfg)
    assert env.config is cfg and len(env.possible_agents) == 3
    with pytest.raises(ValueError, match="either config"):
        slass_env.parallel_env(config=cfg, num_robots=3)
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        slass_env.parallel_env(robots=3)
    with pytest.raises(ValueError, match="render_mode"):
        slass_env.parallel_env(render_mode="ansi")


# ---------------------------------------------------------------------------- episode flow
def test_step_after_the_end_raises():
    env = par(2, max_cycles=2)
    with pytest.raises(RuntimeError):
        env.step({})
    env.reset(seed=0)
    for _ in range(2):
        _, _, terms, truncs, _ = env.step({})
    assert all(truncs.values()) and not any(terms.values())
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


def test_missing_agent_stays_put():
    env = par(3)
    env.reset(seed=0)
    before = env.true_robot_positions
    env.step({"robot_1": np.array([1.0, 0.0], np.float32), "robot_2": None})
    after = env.true_robot_positions
    assert np.array_equal(after[0], before[0]) and np.array_equal(after[2], before[2])
    assert not np.array_equal(after[1], before[1])


def _drive(env, robot, direction, limit=10):
    """Step with ``robot`` heading along ``direction`` until it stops; (distances before, step output)."""
    prev = env.core.world.distances_to_source()
    for _ in range(limit):
        actions = {a: np.zeros(2, np.float32) for a in env.agents}
        actions[robot] = np.asarray(direction, np.float32)
        out = env.step(actions)
        if out[4][robot]["stopped"][env.possible_agents.index(robot)]:
            return prev, out
        prev = out[4][robot]["distances"]
    raise AssertionError(f"{robot} did not stop within {limit} cycles")


@pytest.mark.parametrize("sharing", ["team", "individual"])
def test_stopped_agent_stays_until_the_end(sharing):
    k = 2
    env = par(k, robot_starts=((107.0, 100.0), (100.0, 112.0)), reward_sharing=sharing)
    env.reset(seed=11)
    s = block_slices(k)
    prev, (obs, rewards, terms, truncs, infos) = _drive(env, "robot_0", (-1.0, 0.0))
    d = infos["robot_0"]["distances"]
    if sharing == "individual":
        assert rewards["robot_0"] == pytest.approx((prev[0] - d[0]) + 10.0, abs=1e-12)
        assert rewards["robot_1"] == pytest.approx(prev[1] - d[1], abs=1e-12)
    else:
        assert rewards["robot_0"] == rewards["robot_1"] == pytest.approx(np.mean(prev - d), abs=1e-12)
    assert env.agents == ["robot_0", "robot_1"]
    assert not any(terms.values()) and not any(truncs.values())
    assert list(obs["robot_0"][s["stopped"]]) == [1.0, 0.0]  # own flag first
    assert list(obs["robot_1"][s["stopped"]]) == [0.0, 1.0]
    frozen = env.true_robot_positions[0].copy()
    ranges = []
    for _ in range(4):
        obs, rewards, terms, truncs, infos = env.step(
            {"robot_0": np.array([1.0, 0.0], np.float32), "robot_1": np.zeros(2, np.float32)}
        )
        assert env.agents == ["robot_0", "robot_1"], "a stopped robot stays an agent until the episode ends"
        assert set(obs) == set(rewards) == set(terms) == {"robot_0", "robot_1"}
        assert np.array_equal(env.true_robot_positions[0], frozen)
        if sharing == "individual":
            assert rewards["robot_0"] == 0.0
        ranges.append(float(obs["robot_0"][s["source_range"]][0]))
    assert len(set(ranges)) == 4, "a stopped robot keeps measuring"
    prev, (obs, rewards, terms, truncs, infos) = _drive(env, "robot_1", (0.0, -1.0))
    d = infos["robot_1"]["distances"]
    assert terms == {"robot_0": True, "robot_1": True} and truncs == {"robot_0": False, "robot_1": False}
    assert all(info["success"] for info in infos.values())
    assert env.agents == []
    if sharing == "individual":
        assert rewards["robot_0"] == 0.0
        assert rewards["robot_1"] == pytest.approx((prev[1] - d[1]) + 10.0, abs=1e-12)
    else:
        assert rewards["robot_0"] == rewards["robot_1"] == pytest.approx(np.mean(prev - d) + 10.0, abs=1e-12)
    assert np.array_equal(env.true_robot_positions[0], frozen)


def test_individual_rewards_average_to_the_team_reward():
    kw = dict(k=3, reward_time=0.1, reward_separation=0.5, robot_starts=((0.0, 0.0), (3.0, 0.0), (0.0, 5.0)))
    team, ind = par(reward_sharing="team", **kw), par(reward_sharing="individual", **kw)
    team.reset(seed=8)
    ind.reset(seed=8)
    rng = np.random.default_rng(8)
    for _ in range(8):
        actions = random_actions(team, rng)
        rt, ri = team.step(actions)[1], ind.step(actions)[1]
        violations = team.core.world.separation_violations()
        # individual terms count each close pair for both robots: mean penalty = 2 x / K
        expected = rt["robot_0"] + 0.5 * violations - 0.5 * 2 * violations / 3
        assert np.mean(list(ri.values())) == pytest.approx(expected, abs=1e-12)


# ---------------------------------------------------------------------------- determinism
PLAN = [(123, 15), (None, 15), (7, 15), (None, 15)]


@pytest.mark.parametrize("k", [1, 3])
def test_same_seed_same_actions_same_episodes(k):
    a = run_plan(par(k, max_cycles=12), PLAN)
    b = run_plan(par(k, max_cycles=12), PLAN)
    assert any(rec[0] == "step" and rec[6] == [] for rec in a)
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b)):
        assert_same(x, y, f"record {i}")


def test_reseeding_the_same_env_repeats_and_other_seed_differs():
    env = par(2, max_cycles=12)
    first = run_plan(env, PLAN)
    again = run_plan(env, PLAN)
    for i, (x, y) in enumerate(zip(first, again)):
        assert_same(x, y, f"record {i}")
    resets = [rec for rec in first if rec[0] == "reset"]
    assert not np.array_equal(resets[0][1]["robot_0"], resets[1][1]["robot_0"])
    other = run_plan(par(2, max_cycles=12), [(124, 15)])
    assert not np.array_equal(other[0][1]["robot_0"], first[0][1]["robot_0"])
    assert not np.array_equal(other[5][1]["robot_1"], first[5][1]["robot_1"])


def test_aec_same_seed_same_episode():
    def play(env):
        rng = np.random.default_rng(0)
        env.reset(seed=42)
        out = []
        for agent in env.agent_iter(max_iter=40):
            obs, r, term, trunc, info = env.last()
            out.append((agent, obs, r, term, trunc, info))
            env.step(None if term or trunc else rng.uniform(-1, 1, 2).astype(np.float32))
        return out

    a, b = play(aec(3, max_cycles=6)), play(aec(3, max_cycles=6))
    assert len(a) == len(b) > 0
    for i, (x, y) in enumerate(zip(a, b)):
        assert_same(x, y, f"turn {i}")


# ---------------------------------------------------------------------------- action validation
def _bad_action_cases(k):
    ok = {a: np.zeros(2, np.float32) for a in [f"robot_{i}" for i in range(k)]}
    last = f"robot_{k - 1}"
    return {
        "nan": ({**ok, last: np.array([np.nan, 0.0], np.float32)}, "finite"),
        "inf": ({**ok, last: np.array([0.0, np.inf])}, "finite"),
        "wrong_shape_3": ({**ok, last: np.zeros(3, np.float32)}, "shape"),
        "wrong_shape_1x2": ({**ok, last: np.zeros((1, 2), np.float32)}, "shape"),
        "scalar": ({**ok, last: np.float32(1.0)}, "shape"),
        "strings": ({**ok, last: np.array(["a", "b"])}, "dtype|numeric"),
        "object": ({**ok, last: np.array([object(), object()], dtype=object)}, "dtype|numeric"),
        "unknown_agent": ({**ok, "robot_9": np.zeros(2, np.float32)}, "robot_9"),
        "not_a_dict": ([np.zeros(2, np.float32)] * k, "dict"),
    }


@pytest.mark.parametrize("bad", sorted(_bad_action_cases(2)))
@pytest.mark.parametrize("k", [1, 3])
def test_bad_actions_raise_and_change_nothing(k, bad):
    actions, match = _bad_action_cases(k)[bad]
    env, twin = par(k), par(k)
    env.reset(seed=21)
    twin.reset(seed=21)
    rng = np.random.default_rng(1)
    plan = [random_actions(env, rng) for _ in range(6)]
    for a in plan[:2]:
        env.step(a)
        twin.step(a)
    before = snapshot(env)
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    assert_same(snapshot(env), before, "state")
    for a in plan[2:]:
        assert_same(env.step(a), twin.step(a), "continuation")


# ---------------------------------------------------------------------------- pickling
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_pickle_mid_episode_continues_identically(render_mode):
    env = par(3, render_mode=render_mode, max_cycles=8)
    env.reset(seed=31)
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(random_actions(env, rng))
    clone = pickle.loads(pickle.dumps(env))
    assert clone.agents == env.agents
    for i in range(12):
        actions = random_actions(env, rng)
        assert_same(env.step(actions), clone.step(actions), f"step {i}")
        if not env.agents:
            assert clone.agents == []
            assert_same(env.reset(), clone.reset(), "reset")
    if render_mode == "rgb_array":
        assert np.array_equal(env.render(), clone.render())


# ---------------------------------------------------------------------------- rendering
@pytest.mark.parametrize("k", KS)
def test_rgb_array_frames(k, no_warnings):
    env = par(k, render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    assert f0.min() < f0.max()
    for _ in range(3):
        env.step({a: np.array([1.0, 1.0], np.float32) for a in env.agents})
    f1 = env.render()
    assert f1.shape == f0.shape and not np.array_equal(f0, f1)
    env.close()


def test_human_mode_headless(no_warnings):
    import matplotlib.pyplot as plt

    open_before = set(plt.get_fignums())
    env = par(2, render_mode="human")
    env.reset(seed=0)
    env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    assert env.render() is None
    env.close()
    assert set(plt.get_fignums()) == open_before


def test_render_without_mode_returns_none():
    env = par(1)
    env.reset(seed=0)
    assert env.render() is None


# ---------------------------------------------------------------------------- SuperSuit
def _supersuit_venv(k, num_vec_envs=2, **kw):
    import supersuit as ss

    venv = ss.pettingzoo_env_to_vec_env_v1(par(k, **kw))
    return ss.concat_vec_envs_v1(venv, num_vec_envs, num_cpus=0, base_class="stable_baselines3")


@pytest.mark.parametrize("k", [1, 3])
def test_supersuit_vec_env_resets_and_steps(k):
    venv = _supersuit_venv(k, max_cycles=4)
    n = 2 * k
    assert venv.num_envs == n
    assert venv.observation_space.shape == (agent_obs_dim(k),)
    obs = venv.reset()  # SuperSuit's ConcatVecEnv does not take reset(seed=...)
    assert obs.shape == (n, agent_obs_dim(k)) and obs.dtype == np.float32
    rng = np.random.default_rng(0)
    for t in range(1, 7):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
        assert obs.shape == (n, agent_obs_dim(k)) and rewards.shape == (n,) and dones.shape == (n,)
        assert all(venv.observation_space.contains(o) for o in obs)
        assert len(infos) == n and all("distances" in info for info in infos)
        assert bool(dones.all()) == (t == 4) and bool(dones.any()) == (t == 4)
        if t == 4:  # auto-reset: the episode's last observation is kept, a new one returned
            assert all("terminal_observation" in info for info in infos)
            assert np.all(obs[:, -1] == 1.0)  # time_left of the fresh episode
    venv.close()


def test_supersuit_copies_are_independent_episodes():
    """The copies SuperSuit makes (cloudpickle of one env) must not replay one random stream."""
    venv = _supersuit_venv(2)
    obs = venv.reset()
    zero = np.zeros((4, 2), np.float32)
    obs, _, _, infos = venv.step(zero)
    assert not np.array_equal(obs[:2], obs[2:]), "both vector slots run the identical episode"
    assert infos[0]["source_error"] != infos[2]["source_error"]
    venv.close()


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [np.inf, 1.0], [1.0, 0.0, 0.0], "up"])
def test_aec_refuses_a_bad_action_at_the_step_of_the_agent_that_gave_it(bad):
    """The bad action raises at robot_0's own step, naming robot_0; the env is not wedged:
    robot_0 steps again with a valid action and the cycle completes."""
    env = aec(2, max_cycles=5)
    env.reset(seed=0)
    assert env.agent_selection == "robot_0"
    with pytest.raises(ValueError, match="robot_0"):
        env.step(np.array(bad, dtype=object) if isinstance(bad, str) else np.array(bad))
    assert env.agent_selection == "robot_0"
    env.step(np.array([1.0, 0.0], np.float32))
    assert env.agent_selection == "robot_1"
    env.step(np.array([0.0, 1.0], np.float32))
    assert env.unwrapped.core.world.cycle == 1
