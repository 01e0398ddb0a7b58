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
    from policies.learned.policy import SB3Policy
    from train import ppo_shared

    args = ppo_shared.Args(
        num_robots=2, num_robot_particles=10, num_source_particles=10, max_cycles=30, total_timesteps=256,
        n_steps=32, batch_size=32, n_epochs=1, net_arch=(16, 16), num_envs=2, eval_freq=0, checkpoint_freq=0,
        progress=False, out=str(tmp_path), run_name="run", agent_observation="neighbours",
    )  # fmt: skip
    out = ppo_shared.train(args)
    policy = SB3Policy(model=out["model_path"])
    assert policy.requires_agent_observation == "neighbours" and policy.obs_shape == (32,)
    for k in (1, 3, 5):  # Ks it never trained on; the default config's layout is switched for it
        config = SLASSConfig(num_robots=k, num_robot_particles=10, num_source_particles=10, max_cycles=15)
        with pytest.raises(ValueError, match="agent_observation"):
            policy.check(config)
        rec = run_episode(config, policy, seed=k)
        assert rec.cycles == 15 or rec.success


def test_mixed_teams_vec_env_is_its_teams_side_by_side():
    """Teams of K = 1 and 3 in one SB3 VecEnv: the same observations, rewards, ends and
    infos as the two vector envs stepped on their own (seeded from consecutive seeds)."""
    pytest.importorskip("stable_baselines3")
    from train.sb3_vec_env import mixed_teams_vec_env, sb3_agents_vec_env

    def teams():
        cfgs = [SLASSConfig(num_robots=k, num_robot_particles=8, num_source_particles=8, max_cycles=12,
                            agent_observation="neighbours") for k in (1, 3)]  # fmt: skip
        return [sb3_agents_vec_env(2, c, reward_sharing="individual") for c in cfgs]

    mixed, alone = mixed_teams_vec_env(teams()), teams()
    assert mixed.num_envs == 2 * 1 + 2 * 3 and mixed.observation_space == alone[0].observation_space
    mixed.seed(50)
    alone[0].seed(50)
    alone[1].seed(52)  # the second team's batched envs go on from the first's two
    obs = mixed.reset()
    np.testing.assert_array_equal(obs, np.concatenate([v.reset() for v in alone]))
    rng = np.random.default_rng(0)
    ended = np.zeros(mixed.num_envs, dtype=bool)
    for _ in range(15):  # over an episode end (12 cycles) and its autoreset
        a = rng.uniform(-1, 1, (mixed.num_envs, 2)).astype(np.float32)
        o, r, d, infos = mixed.step(a)
        parts = [v.step(x) for v, x in zip(alone, (a[:2], a[2:]), strict=True)]
        np.testing.assert_array_equal(o, np.concatenate([p[0] for p in parts]))
        np.testing.assert_array_equal(r, np.concatenate([p[1] for p in parts]))
        np.testing.assert_array_equal(d, np.concatenate([p[2] for p in parts]))
        assert [i["distance"] for i in infos] == [i["distance"] for p in parts for i in p[3]]
        assert all(mixed.observation_space.contains(x) for x in o)
        ended |= d
    assert ended.all()  # every episode ended (and restarted) on the way
    assert len(mixed.get_attr("num_envs")) == mixed.num_envs


def test_mixed_teams_vec_env_refuses_teams_of_other_spaces():
    pytest.importorskip("stable_baselines3")
    from train.sb3_vec_env import mixed_teams_vec_env, sb3_agents_vec_env

    indexed = [sb3_agents_vec_env(1, SLASSConfig(num_robots=k, num_robot_particles=8, num_source_particles=8))
               for k in (2, 3)]  # fmt: skip
    with pytest.raises(ValueError, match="neighbours"):
        mixed_teams_vec_env(indexed)


@pytest.mark.slow
def test_train_ppo_shared_team_sizes_flag(tmp_path, capsys):
    """``--team-sizes 1,2,3`` trains one agent on the three team sizes at once (its agent-envs
    K * num_envs each); bad lists and the layouts that cannot mix exit 2 before anything is written."""
    pytest.importorskip("stable_baselines3")
    from policies import run_episode
    from policies.learned.policy import SB3Policy
    from slass_lab.cli.main import main

    base = ["train", "ppo-shared", "--num-robots", "2", "--num-robot-particles", "8", "--num-source-particles", "8",
            "--max-cycles", "20", "--total-timesteps", "192", "--n-steps", "8", "--batch-size", "48",
            "--n-epochs", "1", "--net-arch", "8", "8", "--num-envs", "2", "--eval-freq", "0",
            "--checkpoint-freq", "0", "--no-progress", "--out", str(tmp_path)]  # fmt: skip
    for bad, message in ((["--team-sizes", "1,x"], "integers"), (["--team-sizes", "1,3"], "num-robots"),
                         (["--team-sizes", "0,2"], "positive"), (["--team-sizes", "1,2"], "neighbours")):  # fmt: skip
        argv = [*base, "--run-name", "bad", *bad] + (
            [] if message == "neighbours" else ["--agent-observation", "neighbours"]
        )
        try:
            code = main(argv)
        except SystemExit as e:  # argparse's own exit
            code = e.code
        assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    code = main([*base, "--run-name", "mixed", "--agent-observation", "neighbours", "--team-sizes", "1,2,3"])
    assert code == 0
    meta = __import__("json").loads((tmp_path / "mixed" / "metadata.json").read_text())
    assert meta["train_config"]["team_sizes"] == "1,2,3" and meta["total_timesteps"] >= 192
    policy = SB3Policy(model=tmp_path / "mixed" / "final_model.pt")
    for k in (1, 4):
        config = SLASSConfig(num_robots=k, num_robot_particles=8, num_source_particles=8, max_cycles=10)
        rec = run_episode(config, policy, seed=k)
        assert rec.cycles == 10 or rec.success
