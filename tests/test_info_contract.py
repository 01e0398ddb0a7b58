"""Infos a tensor library can stack, and keyword errors the ecosystem understands.

Every env (single, vector under each autoreset mode, PettingZoo parallel and AEC) gives the
same info keys on every step, reset included, each value a numpy int64 or float64 scalar, a 0-d bool
array (a flag) or a numeric array of a fixed shape; ``is_success`` is on every step (False until success). An unknown
keyword is a ``TypeError`` in Python's words (TorchRL's ``GymEnv`` relies on it), naming the
argument and listing the known fields."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import slass_env
from slass_env.task.core import INFO_KEYS

SMALL = dict(num_robot_particles=12, num_source_particles=10, max_cycles=12, source_position=(12.0, 14.0))
NEAR = dict(stop_radius=8.0)  # some episodes end by success, the rest by the time limit


def signature(info: dict) -> dict:
    """key -> (kind, shape, dtype kind): what a tensor library needs to stay the same."""
    out = {}
    for key, v in info.items():
        if isinstance(v, np.ndarray):
            assert v.dtype.kind in "biuf", (key, v.dtype)
            out[key] = ("array", v.shape, v.dtype.kind)
        else:  # a numpy number: it has a dtype, as TorchRL's info reader needs
            assert type(v) in (np.int64, np.float64), (key, type(v))
            out[key] = (type(v).__name__, (), None)
    return out


def seek(pos, src, rng):
    d = (src - pos) / 20.0 + rng.normal(0, 0.2, pos.shape)
    return d.astype(np.float32)


@pytest.mark.parametrize(
    "stop_rule, separation", [("true", "paper"), ("belief", "paper"), ("true", "chance"), ("belief", "chance")]
)
@pytest.mark.parametrize("k", [1, 2, 3])
def test_single_env_info_is_fixed_over_episode_ends(k, stop_rule, separation):
    rule = {"stop_rule": "belief", "stop_confidence": 0.5} if stop_rule == "belief" else {}
    env = gym.make("SLASS-v0", num_robots=k, separation=separation, **rule, **SMALL, **NEAR)
    rng = np.random.default_rng(k)
    _, info = env.reset(seed=k)
    first = signature(info)
    assert set(INFO_KEYS) <= set(first) and ("stop_probability" in first) == (stop_rule == "belief")
    assert first["filter_gated_source"] == ("array", (k,), "b") and first["filter_gated_robot"][1] == (k,)
    assert first["safety_feasible"] == ("array", (), "b") and first["safety_adjusted"][0] == "int64"
    assert first["safety_risk"][0] == "float64" and first["safety_held"][0] == "int64"
    adjusted = 0
    successes = ends = 0
    for _ in range(60):
        u = env.unwrapped
        _, _, term, trunc, info = env.step(seek(u.true_robot_positions, u.true_source_position, rng).ravel())
        assert signature(info) == first
        assert info["is_success"] == info["success"]
        assert not info["is_success"] or term  # success ends the episode
        adjusted += info["safety_adjusted"]
        assert 0.0 <= info["safety_risk"] <= 1.0
        if term or trunc:
            successes += info["is_success"]
            ends += 1
            _, info = env.reset()
            assert signature(info) == first and not info["is_success"]
    # (the chance constraint holds robots that all seek one point: no success needed in 12 cycles)
    assert ends >= 3 and (successes >= 1 or stop_rule == "belief" or separation == "chance"), (ends, successes)
    assert (adjusted > 0) == (separation == "chance" and k > 1)  # the robots seek one point: the filter acts


@pytest.mark.parametrize("separation", ["paper", "chance"])
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_info_is_fixed_in_every_autoreset_mode(mode, separation):
    n, k = 3, 2
    venv = gym.make_vec(
        "SLASS-v0", num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, num_robots=k,
        separation=separation, **SMALL, **NEAR,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    _, info = venv.reset(seed=0)

    def arrays(info):
        out = {}
        for key, v in info.items():
            if key in ("final_obs", "final_info", "_final_obs", "_final_info"):
                continue
            assert isinstance(v, np.ndarray) and v.dtype.kind in "biuf" and v.shape[0] == n, (key, v)
            out[key] = (v.shape, v.dtype)
        return out

    first = arrays(info)
    assert set(INFO_KEYS) | {"_" + key for key in INFO_KEYS} <= set(first)
    ends = 0
    for _ in range(40):
        u = venv.unwrapped
        a = seek(u.true_robot_positions, u.true_source_position[:, None], rng).reshape(n, 2 * k)
        _, _, term, trunc, info = venv.step(a)
        assert arrays(info) == first
        np.testing.assert_array_equal(info["is_success"], info["success"])
        done = term | trunc
        ends += int(done.sum())
        if mode == AutoresetMode.SAME_STEP and done.any():
            final = info["final_info"]
            assert arrays({key: v for key, v in final.items()}) == first
            np.testing.assert_array_equal(final["_is_success"], done)
        if mode == AutoresetMode.DISABLED and done.any():
            _, info = venv.reset(options={"reset_mask": done})
            assert arrays(info) == first
    assert ends >= 3


@pytest.mark.parametrize("separation", ["paper", "chance"])
@pytest.mark.parametrize("aec", [False, True])
def test_pettingzoo_infos_are_fixed_per_agent(aec, separation):
    k = 3
    if not aec:
        env = slass_env.parallel_env(num_robots=k, separation=separation, **SMALL, **NEAR)
        rng = np.random.default_rng(1)
        for episode in range(2):
            _, infos = env.reset(seed=episode)
            first = signature(infos["robot_0"])
            assert "distance" in first and "is_success" in first and set(INFO_KEYS) <= set(first)
            while env.agents:
                pos, src = env.true_robot_positions, env.true_source_position
                a = seek(pos, src, rng)
                _, _, _, _, infos = env.step({agent: a[i] for i, agent in enumerate(env.agents)})
                assert all(signature(i) == first for i in infos.values())
        return
    env = slass_env.env(num_robots=k, separation=separation, **SMALL, **NEAR)
    env.reset(seed=0)
    first = signature(env.infos["robot_0"])
    for _agent in env.agent_iter(max_iter=3 * 40):
        *_, term, trunc, info = env.last()
        assert signature(info) == first
        env.step(None if term or trunc else np.array([1.0, 1.0], np.float32))


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make("SLASS-v0", frameskip=4),
        lambda: gym.make_vec("SLASS-v0", num_envs=2, vectorization_mode="vector_entry_point", frameskip=4),
        lambda: slass_env.SLASSEnv(frameskip=4),
        lambda: slass_env.SLASSVectorEnv(num_envs=2, frameskip=4),
        lambda: slass_env.parallel_env(frameskip=4),
        lambda: slass_env.env(frameskip=4),
        lambda: slass_env.SLASSConfig.paper(2, frameskip=4),
        lambda: slass_env.SLASSConfig().replace(frameskip=4),
    ],
)
def test_an_unknown_keyword_is_a_type_error_in_pythons_words(make):
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'frameskip'; known fields: \[.*'num_robots'"):
        make()


def test_one_dict_of_fields_as_the_positional_argument_is_the_config():
    """RLlib builds an env class as cls(env_config): a dict of fields in place of render_mode."""
    env = slass_env.SLASSEnv({"num_robots": 3, "max_cycles": 7})
    assert env.config.num_robots == 3 and env.config.max_cycles == 7 and env.render_mode is None
    assert slass_env.SLASSEnv({"num_robots": 1, "render_mode": "rgb_array"}).render_mode == "rgb_array"
    with pytest.raises(TypeError, match="unexpected keyword argument 'robots'"):
        slass_env.SLASSEnv({"robots": 3})


def test_a_bad_value_stays_a_value_error():
    with pytest.raises(ValueError, match="num_robots") as e:
        gym.make("SLASS-v0", num_robots=0)
    assert not isinstance(e.value, TypeError)
