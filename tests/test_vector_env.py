"""The native vector env (gym.make_vec("SLASS-v0", vectorization_mode="vector_entry_point")):
the same observations, rewards, episode ends and infos as N single envs under Gymnasium's
SyncVectorEnv, over whole episodes with autoreset, for K = 1, 2, 3 and both beliefs; seeds,
options, autoreset modes, bad input, pickling."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import slass_env
from slass_env import SLASSConfig
from slass_env.envs.vector_env import SLASSVectorEnv

SMALL = dict(num_robot_particles=12, num_source_particles=10, max_cycles=14)


def make_pair(n, mode=AutoresetMode.NEXT_STEP, **kw):
    cfg = {**SMALL, **kw}
    batched = gym.make_vec("SLASS-v0", num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **cfg)
    sync = gym.make_vec(
        "SLASS-v0", num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **cfg
    )
    return batched, sync


def seeking_actions(venv, rng, k):
    """Heads for the true source (so episodes terminate), with noise (so they differ)."""
    d = venv.unwrapped.true_source_position[:, None, :] - venv.unwrapped.true_robot_positions
    return (d.reshape(len(d), 2 * k) / 50.0 + rng.normal(0, 0.3, (len(d), 2 * k))).astype(np.float32)


def assert_info_equal(a: dict, b: dict, path="info"):
    assert set(a) == set(b), (path, sorted(set(a) ^ set(b)))
    for key in a:
        if isinstance(a[key], dict):
            assert_info_equal(a[key], b[key], f"{path}[{key}]")
        elif a[key].dtype == object:
            assert len(a[key]) == len(b[key])
            for x, y in zip(a[key], b[key]):
                if isinstance(x, np.ndarray):
                    np.testing.assert_array_equal(x, y, err_msg=f"{path}[{key}]")
                elif isinstance(x, dict):
                    assert_info_equal(x, y, f"{path}[{key}]")
                else:
                    assert x == y, (path, key, x, y)
        else:
            assert a[key].dtype == b[key].dtype, (path, key, a[key].dtype, b[key].dtype)
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{path}[{key}]")


def run_side_by_side(batched, sync, k, steps, seed=0, rng_seed=1, terminated=None):
    """Step both with the same actions; returns the number of episode ends seen (and
    appends the number of terminations to the list ``terminated`` when given)."""
    ob, ib = batched.reset(seed=seed)
    os_, is_ = sync.reset(seed=seed)
    np.testing.assert_array_equal(ob, os_)
    assert_info_equal(ib, is_)
    rng = np.random.default_rng(rng_seed)
    ends = 0
    for _ in range(steps):
        a = seeking_actions(batched, rng, k)
        rb, rs = batched.step(a), sync.step(a)
        for x, y in zip(rb[:4], rs[:4]):
            np.testing.assert_array_equal(x, y)
        assert rb[1].dtype == rs[1].dtype == np.float64
        assert_info_equal(rb[4], rs[4])
        ends += int(np.sum(rb[2] | rb[3]))
        if terminated is not None:
            terminated.append(int(np.sum(rb[2])))
    return ends


@pytest.mark.parametrize("belief", ["rbpf", "two_stage"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_batched_equals_sync_over_episodes_with_autoreset(k, belief):
    kw = dict(num_robots=k, belief=belief, source_position=(20.0, 20.0), stop_radius=8.0)
    if k == 3:
        kw["source_position"] = "random"
        kw["source_min_distance"] = 12.0
        kw["area"] = (0.0, 0.0, 40.0, 40.0)
    batched, sync = make_pair(3, **kw)
    ends = run_side_by_side(batched, sync, k, steps=40, seed=k)
    assert ends >= 3, "the comparison ran through episode ends and autoresets"


@pytest.mark.parametrize("k,belief,confidence", [(2, "rbpf", 0.5), (3, "two_stage", 0.9)])
def test_batched_equals_sync_over_episodes_with_autoreset_under_the_belief_stop_rule(k, belief, confidence):
    """stop_rule="belief": the robots stop when the belief is confident, episodes end then."""
    kw = dict(num_robots=k, belief=belief, stop_rule="belief", stop_confidence=confidence)
    batched, sync = make_pair(3, **{**kw, "source_position": (20.0, 20.0), "stop_radius": 8.0, "max_cycles": 40})
    terminated = []
    ends = run_side_by_side(batched, sync, k, steps=70, seed=k, terminated=terminated)
    assert ends >= 3, "the comparison ran through episode ends and autoresets"
    assert sum(terminated) >= 2, "episodes ended by the belief's stops"
    info = batched.step(seeking_actions(batched, np.random.default_rng(0), k))[4]
    assert info["stop_probability"].shape == (3, k) and info["_stop_probability"].all()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_batched_equals_sync_with_the_estimate_reward_over_autoresets(mode):
    """reward_estimate: the batched env's shaping term (and its bookkeeping over resets) is the single env's."""
    kw = dict(num_robots=2, source_position=(20.0, 20.0), stop_radius=8.0, reward_estimate=2.5)
    batched, sync = make_pair(3, mode=mode, **kw)
    ends = run_side_by_side(batched, sync, 2, steps=40, seed=2)
    assert ends >= 3, "the comparison ran through episode ends and autoresets"


def test_batched_equals_sync_with_the_batch_kernels_for_many_envs():
    """From 8 envs on the generators go to the kernels as one typed list: same numbers."""
    batched, sync = make_pair(9, num_robots=2, source_position="random")
    run_side_by_side(batched, sync, 2, steps=18, seed=5)


@pytest.mark.parametrize("stop_rule", ["true", "belief"])
@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_other_autoreset_modes_equal_sync(mode, stop_rule):
    kw = dict(num_robots=2, source_position=(20.0, 20.0), stop_radius=8.0, stop_rule=stop_rule, stop_confidence=0.5)
    steps = 30
    if stop_rule == "belief":  # the belief takes longer to be sure than the truth
        kw["max_cycles"], steps = 40, 60
    batched, sync = make_pair(3, mode=mode, **kw)
    assert batched.metadata["autoreset_mode"] == mode
    ob, _ = batched.reset(seed=3)
    sync.reset(seed=3)
    rng = np.random.default_rng(0)
    saw_end, terminated = False, 0
    for _ in range(steps):
        a = seeking_actions(batched, rng, 2)
        rb, rs = batched.step(a), sync.step(a)
        for x, y in zip(rb[:4], rs[:4]):
            np.testing.assert_array_equal(x, y)
        assert_info_equal(rb[4], rs[4])
        done = rb[2] | rb[3]
        terminated += int(rb[2].sum())
        if done.any():
            saw_end = True
            if mode == AutoresetMode.DISABLED:
                ob, ib = batched.reset(options={"reset_mask": done})
                os_, is_ = sync.reset(options={"reset_mask": done.copy()})
                np.testing.assert_array_equal(ob, os_)
                assert_info_equal(ib, is_)
    assert saw_end and (terminated >= 1 or stop_rule == "true")


def test_make_vec_defaults_to_the_vector_entry_point_with_the_single_spaces():
    venv = gym.make_vec("SLASS-v0", num_envs=4, num_robots=3, **SMALL)
    single = gym.make("SLASS-v0", num_robots=3, **SMALL)
    assert isinstance(venv.unwrapped, SLASSVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.single_observation_space == single.observation_space
    assert venv.single_action_space == single.action_space
    assert venv.observation_space.shape == (4, *single.observation_space.shape)
    assert venv.action_space.shape == (4, 6)
    obs, _ = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)


def test_seeds_and_per_env_options():
    venv = SLASSVectorEnv(3, num_robots=2, **SMALL)
    single = gym.make("SLASS-v0", num_robots=2, **SMALL)
    opts = [None, {"source_position": (30.0, 40.0)}, {"source_position": "random"}]
    obs, info = venv.reset(seed=[7, None, 9], options=opts)
    o0, _ = single.reset(seed=7)
    np.testing.assert_array_equal(obs[0], o0)
    o2, i2 = single.reset(seed=9, options={"source_position": "random"})
    np.testing.assert_array_equal(obs[2], o2)
    np.testing.assert_array_equal(info["source_position"][2], i2["source_position"])
    np.testing.assert_array_equal(info["source_position"][1], [30.0, 40.0])
    obs, info = venv.reset(seed=11, options={"source_position": (50.0, 60.0)})
    for i in range(3):
        oi, _ = single.reset(seed=11 + i, options={"source_position": (50.0, 60.0)})
        np.testing.assert_array_equal(obs[i], oi)


def test_options_hook_runs_at_every_reset_including_autoresets():
    calls = []

    def hook(i, seed, options):
        calls.append((i, seed))
        return {"source_position": "random"} if i == 1 else options

    venv = SLASSVectorEnv(2, num_robots=1, options_hook=hook, **{**SMALL, "max_cycles": 3})
    _, info = venv.reset(seed=4)
    assert calls == [(0, 4), (1, 5)]
    first = info["source_position"].copy()
    for _ in range(4):
        _, _, _, _, info = venv.step(np.zeros((2, 2), np.float32))
    assert calls[2:] == [(0, None), (1, None)]
    np.testing.assert_array_equal(info["source_position"][0], first[0])
    assert not np.array_equal(info["source_position"][1], first[1])


def snapshot(venv):
    c = venv.unwrapped.core
    return pickle.dumps(
        (c.world.robot_positions, c.belief._source, c.belief.log_robot_weights, venv.unwrapped._np_randoms)
    )


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda a: a[:, :3], r"actions must have shape \(3, 4\)"),
        (lambda a: np.where(np.arange(3)[:, None] == 2, np.nan, a), r"action of env 2 must be finite"),
        (lambda a: a.astype(object), "real numeric"),
    ],
)
def test_bad_actions_name_the_env_and_change_nothing(bad, match):
    venv = SLASSVectorEnv(3, num_robots=2, **SMALL)
    venv.reset(seed=0)
    before = snapshot(venv)
    with pytest.raises(ValueError, match=match):
        venv.step(bad(np.zeros((3, 4), np.float32)))
    assert snapshot(venv) == before


def test_bad_options_and_seeds_name_the_env_and_change_nothing():
    venv = SLASSVectorEnv(3, num_robots=2, **SMALL)
    venv.reset(seed=0)
    before = snapshot(venv)
    with pytest.raises(ValueError, match=r"env 2: source_position"):
        venv.reset(seed=1, options=[None, None, {"source_position": (1e9, 0.0)}])
    with pytest.raises(ValueError, match=r"env 1: robot_starts"):
        venv.reset(options=[None, {"robot_starts": [[0.0, 0.0]]}, None])
    with pytest.raises(ValueError, match=r"seed of env 1"):
        venv.reset(seed=[1, -3, 2])
    with pytest.raises(ValueError, match="num_envs=3"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.zeros(3, dtype=bool)})
    assert snapshot(venv) == before


def test_stepping_an_ended_env_raises_when_autoreset_is_disabled():
    venv = SLASSVectorEnv(2, num_robots=1, autoreset_mode="Disabled", **{**SMALL, "max_cycles": 2})
    venv.reset(seed=0)
    for _ in range(2):
        *_, trunc, _ = venv.step(np.zeros((2, 2), np.float32))
    assert trunc.all()
    with pytest.raises(RuntimeError, match=r"the episode is over \(env 0\)"):
        venv.step(np.zeros((2, 2), np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        SLASSVectorEnv(2, num_robots=1).step(np.zeros((2, 2)))


@pytest.mark.parametrize("n", [3, 9])  # 9: the generators also go to the kernels as typed lists
def test_pickled_mid_episode_continues_identically(n):
    venv = SLASSVectorEnv(n, num_robots=2, source_position="random", **SMALL)
    venv.reset(seed=2)
    a = np.random.default_rng(0).uniform(-1, 1, (20, n, 4)).astype(np.float32)
    for x in a[:5]:
        venv.step(x)
    twin = pickle.loads(pickle.dumps(venv))
    for x in a[5:]:
        r1, r2 = venv.step(x), twin.step(x)
        for p, q in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(p, q)


def test_belief_views_and_agent_observations():
    venv = SLASSVectorEnv(2, num_robots=3, **SMALL)
    venv.reset(seed=0)
    par = slass_env.parallel_env(num_robots=3, **SMALL)
    obs, _ = par.reset(seed=1)
    agents = venv.agent_observations()
    assert agents.shape == (2, 3, 11 + 3 * 2 + 3)
    for i, name in enumerate(par.possible_agents):
        np.testing.assert_array_equal(agents[1, i], obs[name])
    b = venv.belief(1)
    np.testing.assert_array_equal(b.source_estimate()[0], par.belief.source_estimate()[0])
    with pytest.raises(RuntimeError, match="read-only"):
        b.predict(np.zeros((3, 2)))
    assert venv.true_robot_positions.shape == (2, 3, 2) and not venv.true_robot_positions.flags.writeable


class Wrapped:
    """A belief that is not a ParticleBelief (no batched implementation): an RBPF inside."""

    def __init__(self, config, rng=None, *, robot_starts=None):
        self.inner = slass_env.RBPF(config, rng, robot_starts=robot_starts)
        self.config, self.num_robots, self.health = config, config.num_robots, self.inner.health

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_registered_belief_without_a_batched_implementation_runs_in_both_envs():
    from slass_env.belief.registry import _BELIEFS

    slass_env.register_belief("wrapped_rbpf", Wrapped)
    try:
        batched, sync = make_pair(2, num_robots=2, belief="wrapped_rbpf")
        run_side_by_side(batched, sync, 2, steps=16, seed=1)
        ref, _ = make_pair(2, num_robots=2)  # the same numbers as the batched RBPF
        ob, _ = batched.reset(seed=1)
        np.testing.assert_array_equal(ob, ref.reset(seed=1)[0])
        assert isinstance(batched.unwrapped.belief(0), Wrapped)
    finally:
        _BELIEFS.pop("wrapped_rbpf")
        slass_env.model.config.BELIEF_NAMES.discard("wrapped_rbpf")


def test_vector_env_prints_the_single_envs_observation_table():
    import gymnasium as gym

    envs = gym.make_vec("SLASS-v0", num_envs=2, vectorization_mode="vector_entry_point", **SMALL)
    single = gym.make("SLASS-v0", **SMALL)
    assert envs.observation_table() == single.unwrapped.observation_table()
    assert "time_left" in envs.observation_table()


def test_filter_info_is_the_health_record():
    """info's ``filter_*`` counters are every counter of the filter's FilterHealth record, in its order."""
    env = gym.make("SLASS-v0", num_robots=2, **SMALL)
    env.reset(seed=0)
    for _ in range(3):
        info = env.step(env.action_space.sample())[4]
    record = env.unwrapped.belief.health.as_dict()
    counters = [k for k in info if k.startswith("filter_") and k not in ("filter_gated_source", "filter_gated_robot")]
    assert counters == [f"filter_{k}" for k in record if k != "last_gated"]
    assert all(info[f"filter_{k}"] == v for k, v in record.items() if k != "last_gated")


def test_bad_reset_arguments_are_value_errors_and_a_mistyped_option_warns():
    """As the single env: a mistyped option key warns (it would be ignored); a ``reset_mask``
    inside a per-env entry, a seed that is not an integer and options that are not a dict or a
    list are refused, naming them; a config that is not a ``SLASSConfig`` is refused."""
    cfg = SLASSConfig(num_robots=2, num_robot_particles=10, num_source_particles=10)
    v = SLASSVectorEnv(3, config=cfg)
    with pytest.warns(UserWarning, match="source_positon"):
        v.reset(seed=0, options={"source_positon": (50.0, 50.0)})
    for bad, needle in [(dict(seed=1.5), "seed"), (dict(seed=True), "seed"), (dict(options=5), "options"),
                        (dict(options=[{"reset_mask": [True, False, False]}, None, None]), "reset_mask")]:  # fmt: skip
        with pytest.raises(ValueError, match=needle):
            v.reset(**bad)
    assert v.reset(seed=np.int64(3))[0].shape == (3, v.single_observation_space.shape[0])
    with pytest.raises(ValueError, match="config"):
        SLASSVectorEnv(2, config={"num_robots": 2})
    with pytest.raises(ValueError, match="config"):  # the single env, the same
        slass_env.SLASSEnv(config={"num_robots": 2})


def test_the_single_env_takes_a_numpy_integer_seed_and_refuses_others_naming_seed():
    env = slass_env.SLASSEnv(num_robots=1, num_robot_particles=10, num_source_particles=10)
    np.testing.assert_array_equal(env.reset(seed=np.int64(3))[0], env.reset(seed=3)[0])
    for bad in (-1, 1.5, True, "x"):
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=bad)
    with pytest.raises(ValueError, match="agent_observation"):
        SLASSConfig(agent_observation=np.array(["indexed"]))


def test_a_bad_hook_source_under_same_step_raises_after_the_step_and_reset_goes_on():
    """SAME_STEP learns the ended envs' options only after their last step (the documented
    exception): the ValueError names the env, no env is reset, and reset() recovers."""
    bad_from = []

    def hook(i, seed, options):
        return {"source_position": (1e9, 0.0)} if bad_from else None

    venv = gym.make_vec(
        "SLASS-v0", num_envs=2, vectorization_mode="vector_entry_point", num_robots=1, max_cycles=3,
        num_robot_particles=10, num_source_particles=10, autoreset_mode=AutoresetMode.SAME_STEP, options_hook=hook,
    )  # fmt: skip
    venv.reset(seed=0)
    zeros = np.zeros((2, 2), np.float32)
    venv.step(zeros)
    venv.step(zeros)
    bad_from.append(True)
    with pytest.raises(ValueError, match="env 0: source_position"):
        venv.step(zeros)  # the third cycle truncates both episodes: their autoresets take the bad source
    assert list(venv.unwrapped.core.world.cycle) == [3, 3]  # stepped, not reset
    with pytest.raises(RuntimeError, match="episode is over"):
        venv.step(zeros)
    bad_from.clear()
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (2, venv.single_observation_space.shape[0])
    assert list(venv.unwrapped.core.world.cycle) == [0, 0]


@pytest.mark.parametrize("belief", ["rbpf", "two_stage"])
def test_a_belief_view_of_the_vector_env_changes_nothing_in_it(belief):
    """venv.belief(i) is read-only: setting its weights, writing into its arrays, filtering, and
    drawing from its rng all leave env i's later observations as they would have been."""
    kw = dict(num_robots=2, belief=belief, **SMALL)
    touched = gym.make_vec("SLASS-v0", num_envs=3, vectorization_mode="vector_entry_point", **kw)
    clean = gym.make_vec("SLASS-v0", num_envs=3, vectorization_mode="vector_entry_point", **kw)
    touched.reset(seed=4)
    clean.reset(seed=4)
    view = touched.unwrapped.belief(1)
    m = view.log_robot_weights.shape[0]
    with pytest.raises(RuntimeError, match="read-only"):
        view.log_robot_weights = np.full(m, -np.log(m))
    with pytest.raises(ValueError, match="read-only"):
        view.log_robot_weights[:] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        view.log_source_weights[...] = 0.0
    with pytest.raises(RuntimeError, match="read-only"):
        view.predict(np.zeros((2, 2)))
    view.rng.normal(size=1000)  # a copy: env 1's stream does not move
    for arr in (view.log_robot_weights, view.robot_particles, view.source_particles, view.source_hypotheses()[2]):
        arr.flags.writeable = True  # a copy's flag: turning it back on changes only the copy
        arr[...] = 0.0
    view.health.gated_ranges = 99
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
        np.testing.assert_array_equal(touched.step(a)[0], clean.step(a)[0])
    assert touched.unwrapped.belief(1).health.gated_ranges == clean.unwrapped.belief(1).health.gated_ranges
