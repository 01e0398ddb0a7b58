"""The ``"neighbours"`` per-robot observation: one size for every K, invariant to the robots' order."""

from __future__ import annotations

import numpy as np
import pytest

from slass_env import SLASSConfig
from slass_env.task.observation import MAX_NEIGHBOURS, ObservationBuilder


def _inputs(k: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    means = rng.uniform(0, 150, (1, k, 2))
    a = rng.normal(size=(1, k, 2, 2))
    covs = a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(2)
    src = rng.uniform(0, 150, (1, 2))
    b = rng.normal(size=(1, 2, 2))
    s_cov = b @ np.swapaxes(b, -1, -2) + 0.1 * np.eye(2)
    d = np.linalg.norm(means[0, :, None] - means[0, None], axis=-1)
    i, j = np.triu_indices(k, 1)
    pair_ranges = (d[i, j] + rng.normal(0, 0.3, i.size))[None]
    source_ranges = (np.linalg.norm(means[0] - src[0], axis=-1) + rng.normal(0, 0.3, k))[None]
    stopped = (rng.random((1, k)) < 0.3).astype(float)
    return (means, covs, src, s_cov), source_ranges, pair_ranges, stopped, np.array([7])


def _permuted(inputs, perm):
    (means, covs, src, s_cov), source_ranges, pair_ranges, stopped, cycle = inputs
    k = means.shape[1]
    i, j = np.triu_indices(k, 1)
    full = np.zeros((k, k))
    full[i, j] = full[j, i] = pair_ranges[0]
    pi, pj = np.triu_indices(k, 1)
    new_pairs = full[perm][:, perm][pi, pj][None]
    return (means[:, perm], covs[:, perm], src, s_cov), source_ranges[:, perm], new_pairs, stopped[:, perm], cycle


@pytest.mark.parametrize("k", [1, 2, 3, 5, 7])
def test_one_size_for_every_k_within_bounds(k):
    builder = ObservationBuilder(SLASSConfig(num_robots=k, agent_observation="neighbours"))
    obs = builder.per_agent_batch(*_inputs(k))
    low, high = builder.agent_bounds
    assert obs.shape == (1, k, low.size) and low.size == 12 + 5 * MAX_NEIGHBOURS
    assert np.all(obs >= low) and np.all(obs <= high)
    present = obs[0, :, -MAX_NEIGHBOURS:]
    assert np.all(present.sum(axis=1) == min(k - 1, MAX_NEIGHBOURS))  # padding marked absent
    m = MAX_NEIGHBOURS
    relative = obs[0, :, 12 : 12 + 2 * m].reshape(k, m, 2)
    ranges, stopped = obs[0, :, 12 + 2 * m : 12 + 3 * m], obs[0, :, 12 + 3 * m : 12 + 4 * m]
    absent = present == 0
    assert np.all(relative[absent] == 0) and np.all(ranges[absent] == 0) and np.all(stopped[absent] == 0)


@pytest.mark.parametrize("k", [2, 3, 5, 6])
def test_invariant_to_the_robots_order(k):
    builder = ObservationBuilder(SLASSConfig(num_robots=k, agent_observation="neighbours"))
    inputs = _inputs(k, seed=k)
    perm = np.random.default_rng(k).permutation(k)
    a = builder.per_agent_batch(*inputs)[0]
    b = builder.per_agent_batch(*_permuted(inputs, perm))[0]
    np.testing.assert_array_equal(a[perm], b)  # robot perm[i]'s view is robot i's view after relabelling


def test_neighbours_are_nearest_first_with_their_ranges():
    k = 5
    builder = ObservationBuilder(SLASSConfig(num_robots=k, agent_observation="neighbours"))
    inputs = _inputs(k, seed=3)
    obs = builder.per_agent_batch(*inputs)[0]
    means = inputs[0][0][0]
    rel = obs[:, 12 : 12 + 2 * MAX_NEIGHBOURS].reshape(k, MAX_NEIGHBOURS, 2)
    dist = np.linalg.norm(rel, axis=-1)
    assert np.all(np.diff(dist, axis=1) >= 0)
    scale = builder.scale
    nearest = np.argsort(np.where(np.eye(k, dtype=bool), np.inf, np.linalg.norm(means[:, None] - means[None], axis=-1)))
    np.testing.assert_allclose(rel[0, 0], (means[nearest[0, 0]] - means[0]) / scale, rtol=1e-5, atol=1e-6)


def test_own_part_matches_the_indexed_layout_and_bad_name_is_refused():
    k = 3
    inputs = _inputs(k, seed=9)
    idx = ObservationBuilder(SLASSConfig(num_robots=k)).per_agent_batch(*inputs)[0]
    nb = ObservationBuilder(SLASSConfig(num_robots=k, agent_observation="neighbours")).per_agent_batch(*inputs)[0]
    np.testing.assert_array_equal(idx[:, :10], nb[:, :10])  # own estimate, std, source, cov, source range
    with pytest.raises(ValueError, match="agent_observation"):
        SLASSConfig(agent_observation="sorted")


def test_pettingzoo_env_runs_with_neighbours_and_prints_its_table():
    import slass_env

    env = slass_env.parallel_env(
        num_robots=3, agent_observation="neighbours", num_robot_particles=10, num_source_particles=10, max_cycles=30
    )
    obs, _ = env.reset(seed=2)
    for _ in range(30):
        if not env.agents:
            break
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o)
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    table = env.unwrapped.observation_table()
    assert "neighbours_present" in table and "| 28..31 |" in table


@pytest.mark.slow
def test_a_shared_neighbours_agent_runs_at_every_k_and_compare_gives_it_its_layout(tmp_path):
    pytest.importorskip("stable_baselines3")
    from policies import run_episode
    from policies.sb3_policy import SB3Policy
    from train import ppo_shared

    args = ppo_shared.Args(
        num_robots=2, num_robot_particles=10, num_source_particles=10, max_cycles=30, total_timesteps=256,
        n_steps=32, batch_size=32, n_epochs=1, net_arch=(16, 16), num_envs=2, eval_freq=0, checkpoint_freq=0,
        progress=False, out=str(tmp_path), run_name="run", agent_observation="neighbours",
    )  # fmt: skip
    out = ppo_shared.train(args)
    policy = SB3Policy(path=out["model_path"])
    assert policy.requires_agent_observation == "neighbours" and policy.obs_shape == (32,)
    for k in (1, 3, 5):  # Ks it never trained on; the default config's layout is switched for it
        config = SLASSConfig(num_robots=k, num_robot_particles=10, num_source_particles=10, max_cycles=15)
        with pytest.raises(ValueError, match="agent_observation"):
            policy.check(config)
        rec = run_episode(config, policy, seed=k)
        assert rec.cycles == 15 or rec.success
