"""The Gymnasium environment ``SLASS-v0`` (:class:`slass_env.SLASSEnv`).

API conformance (gymnasium and SB3 checkers), registration, spaces and observation
layout as documented, info contents, stopped robots, determinism, action validation,
pickling and rendering. Small particle counts keep it fast, except where the paper's
configuration is the point.
"""

from __future__ import annotations

import copy
import os
import pickle
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from helpers import KS, SMALL, assert_same

import slass_env
from slass_env import RBPF, SLASSConfig, TwoStageFilter

CENTRE, L = 75.0, 75.0
D = float(np.hypot(150.0, 150.0))


def make(k=2, render_mode=None, **kw):
    fields = {**SMALL, **kw}
    return gym.make("SLASS-v0", num_robots=k, render_mode=render_mode, **fields)


def obs_dim(k):
    return 7 * k + 3 + k * (k - 1) // 2 + 1 + k


def documented_size(cls, k):
    """Evaluate the size formula of the docstring's ``Box(low, high, (<formula>,), float32)``."""
    m = re.search(r"Box\(low, high, \((.+?),\), float32\)", cls.__doc__)
    assert m, "no observation-space size formula in the docstring"
    expr = re.sub(r"(?<=[0-9K)])\s*(?=[K(])", "*", m.group(1))
    return eval(expr, {"__builtins__": {}}, {"K": k})


def global_blocks(k):
    """(name, size, low, high) of the centralised observation, from the SLASSEnv docstring."""
    p = k * (k - 1) // 2
    return [
        ("robot_estimates", 2 * k, -2, 2),
        ("robot_std", 2 * k, 0, 1),
        ("source_relative", 2 * k, -3, 3),
        ("source_cov", 3, -1, 1),
        ("source_ranges", k, -1, 2),
        ("robot_ranges", p, -1, 2),
        ("stopped", k, 0, 1),
        ("time_left", 1, 0, 1),
    ]


def block_slices(k):
    out, i = {}, 0
    for name, size, _, _ in global_blocks(k):
        out[name] = slice(i, i + size)
        i += size
    return out


def run_plan(env, plan, action_seed=0):
    """Play ``plan`` = [(reset_seed or None, max_steps), ...] with seeded random actions."""
    rng = np.random.default_rng(action_seed)
    n = env.action_space.shape[0]
    records = []
    for seed, steps in plan:
        obs, info = env.reset(seed=seed)
        records.append(("reset", obs, info))
        for _ in range(steps):
            a = rng.uniform(-1, 1, n).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            records.append(("step", obs, r, term, trunc, info))
            if term or trunc:
                break
    return records


def snapshot(u):
    """Every piece of mutable state of an unwrapped env (copies)."""
    core, w, b = u.core, u.core.world, u.core.belief
    return {
        "robot_positions": w.robot_positions.copy(),
        "stopped": w.stopped.copy(),
        "cycle": w.cycle,
        "source": w.source_position.copy(),
        "meas_rng": copy.deepcopy(w.measurement_rng.bit_generator.state),
        "motion_rng": copy.deepcopy(w.motion_rng.bit_generator.state),
        "filter_rng": copy.deepcopy(b.rng.bit_generator.state),
        "env_rng": copy.deepcopy(u.np_random.bit_generator.state),
        "robot_particles": np.array(b.robot_particles),
        "source_particles": np.array(b.source_particles),
        "log_robot_weights": b.log_robot_weights.copy(),
        "log_source_weights": b.log_source_weights.copy(),
        "source_ranges": np.array(core.source_ranges),
        "robot_ranges": np.array(core.robot_ranges),
        "n_trails": len(core.trails),
        "violations_total": core.violations_total,
        "health": b.health.as_dict(),
        "obs": core.centralised_observation(),
    }


# ---------------------------------------------------------------------------- checkers
@pytest.mark.parametrize("render_mode", [None, "rgb_array", "human"])
@pytest.mark.parametrize("k", KS)
def test_gymnasium_check_env(k, render_mode, no_warnings):
    env = make(k, render_mode=render_mode, max_cycles=30)
    try:
        gym_check_env(env.unwrapped)
    finally:
        env.close()


@pytest.mark.parametrize("k", KS)
def test_gymnasium_check_env_on_made_env(k, no_warnings):
    env = make(k)
    # the only warning allowed: the checker's advice to pass env.unwrapped
    warnings.filterwarnings("ignore", message=".*is different from the unwrapped version")
    gym_check_env(env)
    env.close()


@pytest.mark.parametrize("k", KS)
def test_sb3_check_env_no_warnings(k, no_warnings):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(k)
    sb3_check_env(env, warn=True)
    env.close()


@pytest.mark.parametrize("k", KS)
def test_paper_config_passes_checkers(k, no_warnings):
    """The default (paper) configuration: M_r x M_s = 30x30, 100x100, 300x300."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("SLASS-v0", num_robots=k)
    cfg = env.unwrapped.config
    assert (cfg.num_robot_particles, cfg.num_source_particles) == {1: (30, 30), 2: (100, 100), 3: (300, 300)}[k]
    assert cfg.robot_starts == ((0.0, 0.0), (5.0, 0.0), (0.0, 5.0))[:k]
    assert cfg.source_position == (100.0, 100.0) and cfg.max_cycles == 500
    gym_check_env(env.unwrapped)
    sb3_check_env(env, warn=True)
    env.close()


def test_more_robots_than_the_paper(no_warnings):
    env = make(5)
    assert env.observation_space.shape == (obs_dim(5),) and env.action_space.shape == (10,)
    gym_check_env(env.unwrapped)
    env.close()


# ---------------------------------------------------------------------------- registration
def test_make_with_module_prefix_in_fresh_interpreter():
    code = (
        "import sys, warnings\n"
        "warnings.simplefilter('error')\n"
        "import gymnasium as gym\n"
        "assert 'slass_env' not in sys.modules, 'imported too early'\n"
        "env = gym.make('slass_env:SLASS-v0', num_robots=2, num_robot_particles=20, num_source_particles=20)\n"
        "assert 'slass_env' in sys.modules\n"
        "obs, info = env.reset(seed=0)\n"
        "out = env.step(env.action_space.sample())\n"
        "assert env.observation_space.contains(out[0])\n"
        "print(env.spec.max_episode_steps, type(env.unwrapped).__name__)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["None", "SLASSEnv"]  # no TimeLimit: the env truncates at max_cycles


def test_make_after_import_adds_no_time_limit():
    env = make(2)
    assert isinstance(env.unwrapped, slass_env.SLASSEnv)
    assert env.spec.id == "SLASS-v0"
    assert env.spec.max_episode_steps is None and gym.spec("SLASS-v0").max_episode_steps is None
    wrappers, e = [], env
    while isinstance(e, gym.Wrapper):
        wrappers.append(type(e))
        e = e.env
    assert gym.wrappers.TimeLimit not in wrappers
    env.close()


@pytest.mark.parametrize("max_cycles", [800, 30])
def test_time_limit_follows_max_cycles(max_cycles):
    """gym.make("SLASS-v0", max_cycles=800) runs 800 cycles; time_left reaches 0 on the last."""
    env = make(1, max_cycles=max_cycles, num_robot_particles=5, num_source_particles=5)
    env.reset(seed=0)
    stay = np.zeros(2, dtype=np.float32)
    for t in range(1, max_cycles + 1):
        obs, _, term, trunc, info = env.step(stay)
        assert not term
        assert trunc == (t == max_cycles), t
    assert info["cycle"] == max_cycles and obs[-1] == 0.0
    assert not info["is_success"]
    with pytest.raises(RuntimeError, match="over"):
        env.step(stay)
    env.close()


def test_max_cycles_truncates_the_episode():
    env = make(2, max_cycles=7)
    env.reset(seed=1)
    for t in range(1, 8):
        obs, _, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
        assert not term and trunc == (t == 7)
        assert info["cycle"] == t
        assert obs[-1] == pytest.approx((7 - t) / 7)
    env.close()


def test_make_vec_sync():
    venv = gym.make_vec("SLASS-v0", num_envs=2, vectorization_mode="sync", num_robots=2, **SMALL)
    obs, infos = venv.reset(seed=3)
    assert obs.shape == (2, obs_dim(2)) and obs.dtype == np.float32
    assert not np.array_equal(obs[0], obs[1]), "the two sub-environments got the same seed"
    venv.action_space.seed(0)
    for _ in range(5):
        obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
        assert obs.shape == (2, obs_dim(2))
        assert rew.shape == (2,) and term.shape == (2,) and trunc.shape == (2,)
        assert venv.single_observation_space.contains(obs[0]) and venv.single_observation_space.contains(obs[1])
        assert infos["distances"].shape == (2, 2)
    venv.close()


def test_constructor_arguments():
    cfg = SLASSConfig(num_robots=3, **SMALL, belief="two_stage")
    env = gym.make("SLASS-v0", config=cfg)
    assert env.unwrapped.config is cfg
    assert env.observation_space.shape == (obs_dim(3),)
    env.reset(seed=0)
    assert isinstance(env.unwrapped.belief, TwoStageFilter)
    with pytest.raises(ValueError, match="either config"):
        slass_env.SLASSEnv(config=cfg, num_robots=2)
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        slass_env.SLASSEnv(num_robot=2)
    with pytest.raises(ValueError, match="render_mode"):
        slass_env.SLASSEnv(render_mode="ansi")


def test_step_or_render_before_reset_raises():
    env = slass_env.SLASSEnv(num_robots=2, render_mode="rgb_array", **SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.render()


# ---------------------------------------------------------------------------- spaces, observations
@pytest.mark.parametrize("k", KS)
def test_spaces_match_documentation(k):
    env = make(k)
    osp, asp = env.observation_space, env.action_space
    assert isinstance(osp, gym.spaces.Box) and isinstance(asp, gym.spaces.Box)
    assert osp.shape == (obs_dim(k),) and osp.dtype == np.float32
    assert asp.shape == (2 * k,) and asp.dtype == np.float32
    assert np.all(asp.low == -1) and np.all(asp.high == 1)
    low = np.concatenate([np.full(s, lo, np.float32) for _, s, lo, _ in global_blocks(k)])
    high = np.concatenate([np.full(s, hi, np.float32) for _, s, _, hi in global_blocks(k)])
    assert np.array_equal(osp.low, low) and np.array_equal(osp.high, high)
    assert low.size == obs_dim(k)
    assert env.unwrapped.observation_space is env.unwrapped.observation_space
    table = env.unwrapped.observation_table()
    for name, _, _, _ in global_blocks(k):
        if name == "robot_ranges" and k == 1:
            continue
        assert name in table
    env.close()


@pytest.mark.parametrize("k", KS)
def test_docstring_size_formula_matches_its_table(k):
    assert documented_size(slass_env.SLASSEnv, k) == sum(size for _, size, _, _ in global_blocks(k))


@pytest.mark.parametrize("k", KS)
def test_first_observation_reads_the_belief(k):
    """At reset the robot particles sit on the true starts: the layout is as documented."""
    env = make(k)
    obs, _ = env.reset(seed=5)
    u, s = env.unwrapped, block_slices(k)
    starts = u.config.starts_array
    np.testing.assert_allclose(obs[s["robot_estimates"]], ((starts - CENTRE) / L).ravel(), atol=1e-6)
    np.testing.assert_allclose(obs[s["robot_std"]], 0.0, atol=1e-6)
    s_mean, s_cov = u.belief.source_estimate()
    r_mean, _ = u.belief.robot_estimate()
    np.testing.assert_allclose(obs[s["source_relative"]], np.clip((s_mean - r_mean) / L, -3, 3).ravel(), atol=1e-6)
    sx, sy = np.sqrt(np.diag(s_cov))
    np.testing.assert_allclose(obs[s["source_cov"]], [sx / L, sy / L, s_cov[0, 1] / (sx * sy)], atol=1e-6)
    np.testing.assert_allclose(obs[s["source_ranges"]], u.core.source_ranges / D, atol=1e-6)
    np.testing.assert_allclose(obs[s["robot_ranges"]], np.asarray(u.core.robot_ranges) / D, atol=1e-6)
    assert np.all(obs[s["stopped"]] == 0.0)
    assert obs[s["time_left"]][0] == 1.0
    env.close()


@pytest.mark.parametrize("k", KS)
def test_random_rollouts_stay_in_spaces_and_share_no_memory(k):
    env = make(k, max_cycles=25)
    u = env.unwrapped
    env.action_space.seed(100 + k)
    obs, info = env.reset(seed=k)
    steps = 0
    for episode in range(2):
        if episode:
            obs, info = env.reset()
        assert obs.dtype == np.float32 and obs in env.observation_space
        done = False
        while not done:
            new_obs, r, term, trunc, info = env.step(env.action_space.sample())
            steps += 1
            assert isinstance(new_obs, np.ndarray) and new_obs.dtype == np.float32
            assert env.observation_space.contains(new_obs), new_obs
            assert type(r) is float and np.isfinite(r)
            assert type(term) is bool and type(trunc) is bool
            assert not np.shares_memory(new_obs, obs)
            internals = [
                u.belief.robot_particles,
                u.belief.source_particles,
                u.belief.log_robot_weights,
                u.belief.log_source_weights,
                u.core.world.robot_positions,
                u.core.world.stopped,
                np.asarray(u.core.source_ranges),
                np.asarray(u.core.robot_ranges),
            ]
            for arr in internals:
                assert not np.shares_memory(new_obs, arr)
                for key in ("distances", "robot_errors", "stopped"):
                    assert not np.shares_memory(info[key], arr), key
            obs, done = new_obs, term or trunc
    assert steps == 50
    env.close()


def test_observation_stays_in_bounds_far_outside_the_area():
    """Entries are clipped into their bounds even when the robots leave the area."""
    env = make(2, max_cycles=400)
    env.reset(seed=0)
    s = block_slices(2)
    for _ in range(250):
        obs, *_ = env.step(np.full(4, -1.0, dtype=np.float32))
        assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
    assert np.all(obs[s["robot_estimates"]] == -2.0), "robots are ~250 m outside: the estimates saturate"


def test_integer_and_list_actions_are_accepted():
    envs = [make(2) for _ in range(3)]
    for e in envs:
        e.reset(seed=12)
    for a in ([1, 0, 0, -1], [0, 1, -1, 1]):
        outs = [
            envs[0].step(np.asarray(a, dtype=np.float32)),
            envs[1].step(np.asarray(a, dtype=np.int64)),
            envs[2].step([float(x) for x in a]),
        ]
        assert_same(outs[0], outs[1])
        assert_same(outs[0], outs[2])


def test_returned_observation_can_be_mutated_without_effect():
    env_a, env_b = make(2), make(2)
    oa, _ = env_a.reset(seed=9)
    env_b.reset(seed=9)
    oa[:] = 0.0
    a = np.array([1, 0, 0, 1], dtype=np.float32)
    out_a, _out_b = env_a.step(a), env_b.step(a)
    out_a[4]["distances"][:] = -1.0
    assert_same(env_a.step(a)[0], env_b.step(a)[0])
    assert np.array_equal(env_a.unwrapped.true_robot_positions, env_b.unwrapped.true_robot_positions)


# ---------------------------------------------------------------------------- info, ground truth
@pytest.mark.parametrize("k", KS)
def test_info_contents(k):
    env = make(k, belief="rbpf")
    obs, info = env.reset(seed=2)
    u = env.unwrapped
    env.action_space.seed(2)
    for t in range(6):
        keys = {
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
        }
        assert keys <= set(info)
        assert type(info["cycle"]) is np.int64 and info["cycle"] == t
        pos, src = u.true_robot_positions, u.true_source_position
        assert info["distances"].shape == (k,)
        np.testing.assert_allclose(info["distances"], np.linalg.norm(pos - src, axis=1), rtol=1e-12)
        s_mean, _ = u.belief.source_estimate()
        r_mean, _ = u.belief.robot_estimate()
        assert type(info["source_error"]) is np.float64
        assert info["source_error"] == pytest.approx(np.linalg.norm(s_mean - src), rel=1e-12)
        assert info["robot_errors"].shape == (k,)
        np.testing.assert_allclose(info["robot_errors"], np.linalg.norm(r_mean - pos, axis=1), rtol=1e-9, atol=1e-12)
        assert type(info["min_separation"]) is np.float64
        if k == 1:
            assert info["min_separation"] == float("inf")
            assert info["separation_violations"] == 0
        else:
            pair = [np.linalg.norm(pos[i] - pos[j]) for i in range(k) for j in range(i + 1, k)]
            assert info["min_separation"] == pytest.approx(min(pair), rel=1e-12)
            assert info["separation_violations"] == sum(d < u.config.d_min for d in pair)
        assert type(info["separation_violations"]) is np.int64 and type(info["separation_violations_total"]) is np.int64
        assert info["stopped"].shape == (k,) and info["stopped"].dtype == bool
        assert info["success"].shape == () and info["success"].dtype == bool and not info["success"]
        for key in ("gated_ranges", "weight_resets", "robot_resamples", "source_resamples"):
            assert type(info[f"filter_{key}"]) is np.int64, key
        obs, r, term, trunc, info = env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("k", KS)
def test_ground_truth_views_are_read_only_copies(k):
    env = make(k)
    env.reset(seed=0)
    u = env.unwrapped
    pos, src = u.true_robot_positions, u.true_source_position
    assert pos.shape == (k, 2) and src.shape == (2,)
    assert np.array_equal(pos, u.config.starts_array) and np.array_equal(src, [100.0, 100.0])
    with pytest.raises(ValueError):
        pos[0, 0] = 1.0
    with pytest.raises(ValueError):
        src[0] = 1.0
    assert not np.shares_memory(pos, u.core.world.robot_positions)
    assert not np.shares_memory(src, u.core.world.source_position)
    assert u.stopped.shape == (k,) and not u.stopped.flags.writeable
    assert isinstance(u.belief, RBPF) and u.belief is u.core.belief
    env.step(env.action_space.sample())
    assert np.array_equal(pos, u.config.starts_array), "the returned copy followed the world"
    env.close()


def test_belief_is_the_chosen_one():
    env = make(2, belief="two_stage")
    env.reset(seed=0)
    assert isinstance(env.unwrapped.belief, TwoStageFilter)
    env.close()


# ---------------------------------------------------------------------------- dynamics, rewards
def test_zero_action_stays_put_and_earns_nothing():
    env = make(2)
    env.reset(seed=0)
    u = env.unwrapped
    before = u.true_robot_positions
    _, r, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
    assert np.array_equal(u.true_robot_positions, before)
    assert r == 0.0 and not term and not trunc
    env.close()


def test_action_is_a_direction_of_unit_step():
    """||c|| = step_length whatever the action's norm (no control error here)."""
    env = make(2, sigma_c2=0.0)
    env.reset(seed=0)
    u = env.unwrapped
    before = u.true_robot_positions
    env.step(np.array([0.3, 0.4, -0.05, 0.0], dtype=np.float32))
    np.testing.assert_allclose(u.true_robot_positions - before, [[0.6, 0.8], [-1.0, 0.0]], atol=1e-6)


def test_scaled_actions_give_the_same_trajectory():
    env_a, env_b = make(3), make(3)
    env_a.reset(seed=4)
    env_b.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, 6).astype(np.float32)
        oa, ra, *_ = env_a.step(a)
        ob, rb, *_ = env_b.step(a * np.float32(0.5))
        assert np.array_equal(oa, ob) and ra == rb


def test_reward_is_the_mean_progress():
    env = make(3, reward_progress=2.0, reward_time=0.25)
    _, info = env.reset(seed=6)
    env.action_space.seed(6)
    for _ in range(10):
        prev = info["distances"]
        _, r, term, _, info = env.step(env.action_space.sample())
        assert not term
        assert r == pytest.approx(2.0 * np.mean(prev - info["distances"]) - 0.25, abs=1e-12)


@pytest.mark.parametrize("k", [1, 3])
def test_estimate_reward_is_the_decrease_of_the_source_error(k):
    """reward_estimate adds w (e(n-1) - e(n)), e = info["source_error"]; the episode itself
    (observations, infos) is the same as without it, and the default w = 0 adds nothing."""
    plain, shaped = make(k, source_position="random"), make(k, source_position="random", reward_estimate=3.0)
    obs_p, info_p = plain.reset(seed=11)
    obs_s, info_s = shaped.reset(seed=11)
    rng = np.random.default_rng(3)
    gains = []
    for _ in range(25):
        a = rng.uniform(-1, 1, 2 * k).astype(np.float32)
        prev = info_s["source_error"]
        obs_p, r_p, term, trunc, info_p = plain.step(a)
        obs_s, r_s, _, _, info_s = shaped.step(a)
        np.testing.assert_array_equal(obs_p, obs_s)
        assert info_p["source_error"] == info_s["source_error"]
        assert r_s - r_p == pytest.approx(3.0 * (prev - info_s["source_error"]), abs=1e-9)
        gains.append(prev - info_s["source_error"])
        if term or trunc:
            break
    assert np.ptp(gains) > 0.1, "the source error moved: the term was exercised"


def test_separation_violations_counted_and_penalised():
    env = make(3, robot_starts=((50.0, 50.0), (52.0, 50.0), (20.0, 20.0)), reward_separation=1.5, reward_time=0.25)
    _, info = env.reset(seed=0)
    assert info["min_separation"] == 2.0
    assert info["separation_violations"] == 1 and info["separation_violations_total"] == 0
    for t in range(1, 4):
        _, r, _, _, info = env.step(np.zeros(6, dtype=np.float32))
        assert info["min_separation"] == 2.0
        assert info["separation_violations"] == 1 and info["separation_violations_total"] == t
        assert r == -1.5 - 0.25
    env.close()


def test_default_reward_does_not_penalise_separation():
    env = make(2, robot_starts=((50.0, 50.0), (52.0, 50.0)))
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["separation_violations"] == 1 and r == 0.0


def _drive_until_stopped(env, robot, direction, k, limit=10):
    for _ in range(limit):
        a = np.zeros(2 * k, dtype=np.float32)
        a[2 * robot : 2 * robot + 2] = direction
        out = env.step(a)
        if out[4]["stopped"][robot]:
            return out
    raise AssertionError(f"robot {robot} did not stop in {limit} steps")


def test_stopped_robot_keeps_measuring_and_episode_ends_when_all_stop():
    k = 2
    env = make(k, robot_starts=((107.0, 100.0), (100.0, 112.0)))
    _, info = env.reset(seed=11)
    u = env.unwrapped
    s = block_slices(k)
    obs, r, term, trunc, info = _drive_until_stopped(env, 0, (-1.0, 0.0), k)
    assert not term and not trunc and not info["success"]
    assert info["distances"][0] <= 5.0 and list(info["stopped"]) == [True, False]
    assert list(obs[s["stopped"]]) == [1.0, 0.0]
    frozen = u.true_robot_positions[0].copy()
    ranges, resamples = [], u.belief.health.robot_resamples
    for _ in range(4):  # robot 0 is told to move away; it must not
        obs, r, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32))
        assert np.array_equal(u.true_robot_positions[0], frozen)
        assert not term and list(obs[s["stopped"]]) == [1.0, 0.0]
        ranges.append(float(u.core.source_ranges[0]))
    assert len(set(ranges)) == 4, "a stopped robot keeps measuring (fresh noisy ranges every cycle)"
    assert u.belief.health.robot_resamples > resamples, "the belief keeps being updated"
    info["distances"]
    obs, r, term, trunc, info = _drive_until_stopped(env, 1, (0.0, -1.0), k)
    assert term is True and trunc is False and info["success"]
    assert list(obs[s["stopped"]]) == [1.0, 1.0]
    assert np.array_equal(u.true_robot_positions[0], frozen)


def test_single_robot_success_bonus():
    env = make(1, robot_starts=((107.0, 100.0),), reward_success=10.0)
    _, info = env.reset(seed=3)
    for _ in range(10):
        prev = info["distances"]
        _, r, term, trunc, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        progress = float(np.mean(prev - info["distances"]))
        if term:
            break
        assert r == pytest.approx(progress, abs=1e-12)
    assert term and not trunc and info["success"]
    assert r == pytest.approx(progress + 10.0, abs=1e-12)


# ---------------------------------------------------------------------------- determinism
PLAN = [(123, 15), (None, 15), (7, 15), (None, 15)]


@pytest.mark.parametrize("k,belief", [(1, "rbpf"), (3, "rbpf"), (2, "two_stage")])
def test_same_seed_same_actions_same_episodes(k, belief):
    a = run_plan(make(k, max_cycles=12, belief=belief), PLAN)
    b = run_plan(make(k, max_cycles=12, belief=belief), PLAN)
    assert [rec[0] for rec in a].count("reset") == 4
    assert any(rec[0] == "step" and rec[4] for rec in a), "some episode should truncate at max_cycles"
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b)):
        assert_same(x, y, f"record {i}")


def test_reseeding_the_same_env_repeats_and_other_seed_differs():
    env = make(2, max_cycles=12)
    first = run_plan(env, PLAN)
    again = run_plan(env, PLAN)  # the same env object, re-seeded by the plan's first reset
    for i, (x, y) in enumerate(zip(first, again)):
        assert_same(x, y, f"record {i}")
    # reset() without a seed continues the generator: a new episode, not a replay
    resets = [rec for rec in first if rec[0] == "reset"]
    assert not np.array_equal(resets[0][1], resets[1][1])
    other = run_plan(make(2, max_cycles=12), [(124, 15)])
    assert not np.array_equal(other[0][1], first[0][1])
    assert not np.array_equal(other[5][1], first[5][1])


# ---------------------------------------------------------------------------- action validation
BAD_ACTIONS = {
    "nan": (lambda k: np.array([np.nan] + [0.0] * (2 * k - 1), dtype=np.float32), "finite"),
    "inf": (lambda k: np.array([0.0] * (2 * k - 1) + [np.inf]), "finite"),
    "-inf": (lambda k: np.full(2 * k, -np.inf), "finite"),
    "too_long": (lambda k: np.zeros(2 * k + 1, dtype=np.float32), "shape"),
    "too_short": (lambda k: np.zeros(2 * k - 1, dtype=np.float32), "shape"),
    "matrix": (lambda k: np.zeros((k, 2), dtype=np.float32), "shape"),
    "scalar": (lambda k: np.float32(0.5), "shape"),
    "strings": (lambda k: np.array(["a"] * (2 * k)), "dtype|numeric"),
    "object": (lambda k: np.array([object()] * (2 * k), dtype=object), "dtype|numeric"),
    "none": (lambda k: None, "dtype|numeric"),
    "complex": (lambda k: np.zeros(2 * k, dtype=complex), "dtype|numeric"),
}


@pytest.mark.parametrize("bad", sorted(BAD_ACTIONS))
@pytest.mark.parametrize("k", [1, 3])
def test_bad_action_raises_and_changes_nothing(k, bad):
    make_bad, match = BAD_ACTIONS[bad]
    env, twin = make(k), make(k)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (6, 2 * k)).astype(np.float32)
    env.reset(seed=21)
    twin.reset(seed=21)
    for a in actions[:2]:
        env.step(a)
        twin.step(a)
    before = snapshot(env.unwrapped)
    with pytest.raises(ValueError, match=match):
        env.step(make_bad(k))
    assert_same(snapshot(env.unwrapped), before, "state")
    for a in actions[2:]:
        assert_same(env.step(a), twin.step(a), "continuation")


# ---------------------------------------------------------------------------- pickling
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("unwrapped", [True, False], ids=["unwrapped", "made"])
def test_pickle_mid_episode_continues_identically(unwrapped, render_mode):
    env = make(2, render_mode=render_mode, max_cycles=8)
    if unwrapped:
        env = env.unwrapped
    env.reset(seed=31)
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    clone = pickle.loads(pickle.dumps(env))
    actions = rng.uniform(-1, 1, (12, 4)).astype(np.float32)
    for i, a in enumerate(actions):  # runs past the episode end and a seedless reset()
        out, out_clone = env.step(a), clone.step(a)
        assert_same(out, out_clone, f"step {i}")
        if out[2] or out[3]:
            assert_same(env.reset(), clone.reset(), "reset")
    if render_mode == "rgb_array":
        assert np.array_equal(env.render(), clone.render())


def test_deepcopy_mid_episode_continues_identically():
    env = make(2).unwrapped
    env.reset(seed=32)
    env.step(np.ones(4, dtype=np.float32))
    clone = copy.deepcopy(env)
    a = np.array([1, 0, 0, -1], dtype=np.float32)
    assert_same(env.step(a), clone.step(a))


# ---------------------------------------------------------------------------- rendering
@pytest.mark.parametrize("k", KS)
def test_rgb_array_frames(k, no_warnings):
    env = make(k, render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8
    assert f0.ndim == 3 and f0.shape[2] == 3 and f0.shape[0] > 0 and f0.shape[1] > 0
    assert f0.min() < f0.max(), "blank frame"
    for _ in range(3):
        env.step(np.full(2 * k, 1.0, dtype=np.float32))
    f1 = env.render()
    assert f1.shape == f0.shape and f1.dtype == np.uint8
    assert not np.array_equal(f0, f1), "the frame did not change after the robots moved"
    assert not np.shares_memory(f0, f1)
    env.close()


def test_human_mode_in_process(no_warnings):
    import matplotlib.pyplot as plt

    open_before = set(plt.get_fignums())
    env = make(2, render_mode="human")
    env.reset(seed=0)
    for _ in range(2):
        env.step(env.action_space.sample())
    assert env.render() is None
    env.close()
    assert set(plt.get_fignums()) == open_before, "close() must close the human window"


def test_human_mode_headless_subprocess_warns_once():
    """No display: one warning that no window can open, however many frames are drawn."""
    code = (
        "import gymnasium as gym, slass_env\n"
        "env = gym.make('SLASS-v0', render_mode='human', num_robots=2, num_robot_particles=20,"
        " num_source_particles=20)\n"
        "env.reset(seed=0)\n"
        "for _ in range(3):\n"
        "    env.step(env.action_space.sample())\n"
        "assert env.render() is None\n"
        "env.close()\n"
        "import matplotlib\n"
        "print(matplotlib.get_backend().lower())\n"
    )
    environ = {key: v for key, v in os.environ.items() if key not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    res = subprocess.run(
        [sys.executable, "-W", "always", "-c", code], capture_output=True, text=True, timeout=120, env=environ
    )
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("cannot open a window") == 1, res.stderr
    assert res.stderr.count("Warning") == 1, res.stderr
    assert res.stdout.strip() == "agg"


def test_render_without_render_mode_warns_and_returns_none():
    env = slass_env.SLASSEnv(num_robots=1, **SMALL)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
