"""Scenarios as data the core owns: random sources, per-episode reset options, and the
conventions users expect of the environments (is_success, state, Decision.from_env)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from helpers import SMALL, archived

import policies
import slass_env
from policies import Decision
from slass_env import SLASSConfig
from slass_env.envs.gym_env import SLASSEnv
from slass_env.model.scenario import draw_random_source


def gym_env(**kw) -> SLASSEnv:
    return SLASSEnv(**{"num_robots": 2, **SMALL, **kw})


# ---------------------------------------------------------------------------- random sources
def test_random_source_is_drawn_from_the_reset_seed_and_keeps_its_distance():
    env = gym_env(source_position="random")
    sources = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        s = env.true_source_position
        sources.append(s.copy())
        assert np.array_equal(info["source_position"], s)
        x0, y0, x1, y1 = env.config.area
        assert x0 <= s[0] <= x1 and y0 <= s[1] <= y1
        assert np.min(np.hypot(*(env.config.starts_array - s).T)) >= env.config.source_min_distance
    sources = np.array(sources)
    assert len({tuple(s) for s in sources}) == 40  # a new source every seed
    # uniform over the area: every quadrant gets some
    quadrant = (sources[:, 0] > 75).astype(int) * 2 + (sources[:, 1] > 75)
    assert set(quadrant) == {0, 1, 2, 3}
    env.reset(seed=7)
    a = env.true_source_position.copy()
    env.reset(seed=7)
    assert np.array_equal(a, env.true_source_position)


def test_random_source_does_not_change_the_world_noise_streams():
    """The scenario has its own child stream: the first ranges' noise is the same whatever the source."""
    fixed, rand = gym_env(), gym_env(source_position="random")
    fixed.reset(seed=3)
    rand.reset(seed=3)
    d_fixed = np.hypot(*(fixed.true_robot_positions - fixed.true_source_position).T)
    d_rand = np.hypot(*(rand.true_robot_positions - rand.true_source_position).T)
    z_fixed, z_rand = fixed.core.source_ranges, rand.core.source_ranges
    # z = r + sqrt(r sigma_z2) * eps: the same standard normal eps in both
    eps_fixed = (z_fixed - d_fixed) / np.sqrt(d_fixed * 0.1)
    eps_rand = (z_rand - d_rand) / np.sqrt(d_rand * 0.1)
    np.testing.assert_allclose(eps_fixed, eps_rand, rtol=1e-9)


@pytest.mark.parametrize("make", ["gym", "parallel", "aec"])
def test_random_source_works_in_every_env(make):
    if make == "gym":
        env = gym.make("SLASS-v0", source_position="random", **SMALL)
        env.reset(seed=1)
        src = env.unwrapped.true_source_position
    else:
        env = getattr(slass_env, "parallel_env" if make == "parallel" else "env")(source_position="random", **SMALL)
        env.reset(seed=1)
        src = env.unwrapped.true_source_position
    assert not np.array_equal(src, [100.0, 100.0])


def test_random_source_config_refuses_what_cannot_be_met():
    with pytest.raises(ValueError, match="source_min_distance"):
        SLASSConfig(source_position="random", source_min_distance=500.0)
    with pytest.raises(ValueError, match="source_min_distance"):
        SLASSConfig(source_position="random", source_min_distance=3.0)  # inside the stop radius
    with pytest.raises(ValueError, match="source_position"):
        SLASSConfig(source_position="anywhere")


def test_draw_random_source_is_uniform_enough():
    rng = np.random.default_rng(0)
    starts = np.array([[0.0, 0.0], [5.0, 0.0]])
    pts = np.array([draw_random_source((0, 0, 150, 150), starts, 20.0, rng) for _ in range(2000)])
    assert abs(pts[:, 0].mean() - 77) < 4 and abs(pts[:, 1].mean() - 77) < 4


# ---------------------------------------------------------------------------- reset options
def test_reset_options_override_one_episode_then_the_config_is_back():
    env = gym_env()
    env.reset(seed=0, options={"source_position": (40.0, 130.0), "robot_starts": [(10.0, 10.0), (20.0, 10.0)]})
    assert np.array_equal(env.true_source_position, [40.0, 130.0])
    assert np.array_equal(env.true_robot_positions, [[10.0, 10.0], [20.0, 10.0]])
    # the belief starts on the episode's starts
    np.testing.assert_array_equal(env.belief.robot_particles[0], [[10.0, 10.0], [20.0, 10.0]])
    env.reset(seed=0)
    assert np.array_equal(env.true_source_position, [100.0, 100.0])
    assert np.array_equal(env.true_robot_positions, [[0.0, 0.0], [5.0, 0.0]])


def test_reset_option_random_source_on_a_fixed_config():
    env = gym_env()
    env.reset(seed=4, options={"source_position": "random"})
    assert not np.array_equal(env.true_source_position, [100.0, 100.0])


@pytest.mark.parametrize(
    "options, field",
    [
        ({"source_position": (500.0, 0.0)}, "source_position"),
        ({"source_position": (np.nan, 1.0)}, "source_position"),
        ({"source_position": (1.0,)}, "source_position"),
        ({"robot_starts": [(0.0, 0.0), (0.0, 0.0)]}, "robot_starts"),
        ({"robot_starts": [(0.0, 0.0)]}, "robot_starts"),
        ({"robot_starts": [(98.0, 100.0), (0.0, 0.0)]}, "robot_starts"),  # starts inside the stop radius
        ({"robot_starts": [(1e300, 0.0), (0.0, 0.0)]}, "robot_starts"),
    ],
)
@pytest.mark.parametrize("kind", ["gym", "parallel"])
def test_bad_reset_options_name_the_field_and_change_nothing(options, field, kind):
    env = gym_env() if kind == "gym" else slass_env.parallel_env(num_robots=2, **SMALL)
    env.reset(seed=0)
    step = (
        (lambda: env.step(np.ones(4, np.float32)))
        if kind == "gym"
        else (lambda: env.step({a: np.ones(2, np.float32) for a in env.agents}))
    )
    step()
    before = (env.core.world.cycle, env.true_robot_positions.copy(), env.np_random.bit_generator.state)
    with pytest.raises(ValueError, match=field):
        env.reset(seed=5, options=options)
    after = (env.core.world.cycle, env.true_robot_positions.copy(), env.np_random.bit_generator.state)
    assert before[0] == after[0] and np.array_equal(before[1], after[1]) and before[2] == after[2]
    step()  # still usable


# ---------------------------------------------------------------------------- conventions
@pytest.mark.parametrize("kind", ["gym", "parallel"])
def test_is_success_at_the_end_of_every_episode(kind):
    near = {"robot_starts": [(93.0, 100.0), (100.0, 93.0)]}  # 7 m from the source, 2 steps to go
    if kind == "gym":
        env = gym_env(**near)
        _, info = env.reset(seed=0)
        assert not info["is_success"]  # on every step, reset included: False until success
        done, toward = False, np.array([1.0, 0.0, 0.0, 1.0], np.float32)
        while not done:
            _, _, term, trunc, info = env.step(toward)
            done = term or trunc
            assert bool(info["is_success"]) is bool(term and info["success"])
        assert info["is_success"] and term
    else:
        env = slass_env.parallel_env(num_robots=2, **SMALL, **near)
        env.reset(seed=0)
        while env.agents:
            _, _, terms, truncs, infos = env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([0.0, 1.0])})
        assert all(i["is_success"] for i in infos.values()) and all(terms.values())


def test_sb3_monitor_reads_is_success():
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym_env(max_cycles=3), info_keywords=("is_success",))
    env.reset(seed=0)
    info = {}
    for _ in range(3):
        *_, info = env.step(np.zeros(4, np.float32))
    assert "is_success" in info["episode"] and not info["episode"]["is_success"]


def test_parallel_state_is_the_centralised_observation():
    par = slass_env.parallel_env(num_robots=3, **SMALL)
    with pytest.raises(RuntimeError):
        par.state()
    par.reset(seed=2)
    g = gym_env(num_robots=3)
    obs, _ = g.reset(seed=2)
    assert np.array_equal(par.state(), obs)
    assert par.state_space.contains(par.state())
    assert set(par.observation_spaces) == set(par.action_spaces) == set(par.possible_agents)
    assert par.observation_spaces["robot_1"] == par.observation_space("robot_1")


@pytest.mark.parametrize("wrapped", [True, False])
def test_decision_from_env_runs_a_scripted_policy_without_any_other_call(wrapped):
    env = gym.make("SLASS-v0", max_cycles=15, **SMALL) if wrapped else gym_env(max_cycles=15)
    policy = policies.make("flocking")
    obs, _ = env.reset(seed=0)
    for _ in range(15):
        decision = Decision.from_env(env, obs)
        assert decision.config is env.unwrapped.config and decision.cycle == env.unwrapped.core.world.cycle
        obs, _, term, trunc, info = env.step(policy.act(decision).reshape(-1))
        if term or trunc:
            break
    assert info["cycle"] == 15


def test_decision_from_env_refuses_what_is_not_a_slass_env():
    with pytest.raises(ValueError, match="SLASS"):
        Decision.from_env(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="reset"):
        Decision.from_env(gym_env())


def test_sb3_policy_by_name_or_path():
    by_name = policies.make("sb3", model=archived("sac_K2"))
    by_path = policies.make("sb3", model=str(by_name.path))
    assert by_name.path == by_path.path
    with pytest.raises(ValueError, match="K = 3"):
        by_name.check(SLASSConfig(num_robots=3))


def test_replace_num_robots_rederives_the_starts_and_the_particle_preset():
    c = SLASSConfig(num_robots=2).replace(num_robots=3)
    assert c.robot_starts == slass_env.model.default_starts(3) and c.num_robot_particles == 300
    c = SLASSConfig.paper(1).replace(num_robots=2)
    assert (c.num_robot_particles, c.num_source_particles) == (100, 100)
    kept = SLASSConfig(num_robots=2, num_robot_particles=7).replace(num_robots=3)
    assert kept.num_robot_particles == 7  # a value the user chose is kept


def test_a_random_source_setting_that_cannot_be_met_is_refused_at_construction():
    with pytest.raises(ValueError, match="source_min_distance"):
        SLASSConfig(num_robots=1, robot_starts=((75.0, 75.0),), source_position="random", source_min_distance=106.0)
    env = gym_env(num_robots=1, robot_starts=((75.0, 75.0),), source_min_distance=106.0)
    with pytest.raises(ValueError, match="source_min_distance"):  # the same check for a reset option
        env.reset(seed=0, options={"source_position": "random"})


def test_a_feasible_set_of_zero_area_is_refused_at_construction():
    """A start 1e7 m below the area and source_min_distance 1e7 m: only the area's far edge is that
    far (zero area), so no reset could ever draw a source; refused when the config is made."""
    far = dict(num_robots=1, robot_starts=((75.0, 150.0 - 1e7),), source_position="random")
    with pytest.raises(ValueError, match="source_min_distance"):
        SLASSConfig(**far, source_min_distance=1e7)
    cfg = SLASSConfig(**far, source_min_distance=1e7 - 100.0)  # the area's far two thirds: accepted, and it resets
    env = SLASSEnv(config=cfg.replace(**SMALL))
    env.reset(seed=0)
    assert np.hypot(*(env.true_source_position - (75.0, 150.0 - 1e7))) >= 1e7 - 100.0


def test_a_random_source_is_found_whenever_the_config_is_accepted():
    """At the smallest accepted feasible share, rejection sampling still finds a source."""
    cfg = SLASSConfig(num_robots=1, robot_starts=((75.0, 75.0),), source_position="random", source_min_distance=98.0)
    env = SLASSEnv(config=cfg.replace(**SMALL))
    for seed in range(20):
        env.reset(seed=seed)
        assert np.hypot(*(env.true_source_position - 75.0)) >= 98.0


def test_unknown_reset_option_warns_once_per_reset():
    import warnings

    env = gym_env()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset(seed=0, options={"sourc_position": (1.0, 1.0)})
    assert len([w for w in caught if "sourc_position" in str(w.message)]) == 1


@pytest.mark.parametrize("value", [((True, False), (5.0, 0.0)), np.array([[True, False], [False, True]])])
def test_booleans_are_not_positions(value):
    with pytest.raises(ValueError, match="robot_starts"):
        SLASSConfig(num_robots=2, robot_starts=value)
    with pytest.raises(ValueError, match="source_position"):
        gym_env().reset(seed=0, options={"source_position": (True, False)})


def test_large_teams_build_quickly_and_absurd_sizes_are_refused():
    big = SLASSConfig(
        num_robots=1000,
        num_robot_particles=2,
        num_source_particles=2,
        area=(0, 0, 400, 400),
        source_position=(390.0, 390.0),
        stop_radius=5.0,  # the default stop ring of 1000 robots would be 717 m: it holds them 4.5 m apart
    )
    assert len(big.robot_starts) == 1000
    with pytest.raises(ValueError, match="stop_radius"):
        big.replace(stop_radius=None)
    with pytest.raises(ValueError, match="num_robots"):
        SLASSConfig(num_robots=10**6)
    with pytest.raises(ValueError, match="num_robot_particles x num_source_particles"):
        SLASSConfig(num_robot_particles=10**5, num_source_particles=10**4)
