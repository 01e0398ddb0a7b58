"""Decentralised SLASS: every robot its own RBPF from local messages, its own MI decision."""

from __future__ import annotations

import numpy as np
import pytest
from test_vector_env import make_pair, run_side_by_side

from policies import make
from policies.projection import project_one
from policies.rollout import run_episode
from slass_env import SLASSConfig, SLASSEnv, parallel_env
from slass_env.belief.decentralised import (
    BatchedDecentralisedRBPF,
    DecentralisedBelief,
    bytes_per_robot_cycle,
    received_masks,
)
from slass_env.belief.rbpf import BatchedRBPF
from slass_env.model.communication import heard_links
from slass_env.model.geometry import pair_indices

SMALL = dict(num_robot_particles=12, num_source_particles=10)


@pytest.mark.parametrize(
    "fields, name",
    [
        ({"decentralised": "yes"}, "decentralised"),
        ({"decentralised": True, "belief": "two_stage"}, "decentralised"),
        ({"communication_radius": 30.0}, "communication_radius"),  # without decentralised=True
        ({"message_dropout": 0.2}, "message_dropout"),
        ({"decentralised": True, "communication_radius": 0.0}, "communication_radius"),
        ({"decentralised": True, "communication_radius": float("nan")}, "communication_radius"),
        ({"decentralised": True, "message_dropout": 1.0}, "message_dropout"),
        ({"decentralised": True, "message_dropout": -0.1}, "message_dropout"),
        ({"decentralised": True, "sigma_c2": 0.0, "communication_radius": 10.0}, "sigma_c2"),
        ({"decentralised": True, "sigma_c2": 0.0, "message_dropout": 0.1}, "sigma_c2"),
    ],
)
def test_bad_fields_are_refused_naming_them(fields, name):
    with pytest.raises(ValueError, match=name):
        SLASSConfig(num_robots=2, **fields)


def test_links_follow_the_radius_and_the_losses():
    pos = np.array([[[0.0, 0.0], [10.0, 0.0], [50.0, 0.0]]])
    heard = heard_links(pos, 20.0, 0.0)
    assert heard[0].tolist() == [[True, True, False], [True, True, False], [False, False, True]]
    assert heard_links(pos, None, 0.0).all()
    u = np.full((1, 3, 3), 0.9)
    u[0, 0, 1] = 0.1  # robot 0 loses robot 1's message, only that one
    heard = heard_links(pos, None, 0.5, u)
    assert not heard[0, 0, 1] and heard[0, 1, 0] and heard[0].diagonal().all()
    with pytest.raises(ValueError, match="uniforms"):
        heard_links(pos, None, 0.5)


def test_a_pair_range_is_used_only_with_both_ends_heard():
    heard = np.array([[[True, True, False], [True, True, True], [False, True, True]]])
    src, rr = received_masks(heard, pair_indices(3))  # pairs (0,1), (0,2), (1,2)
    assert src[0].tolist() == heard[0].tolist()
    assert rr[0].tolist() == [[True, False, False], [True, True, True], [False, False, True]]
    assert bytes_per_robot_cycle(10) - bytes_per_robot_cycle(5) == 4 * 5  # linear in K


def _filters(k, **fields):
    cfg = SLASSConfig(num_robots=k, decentralised=True, **SMALL, **fields)
    return cfg, BatchedDecentralisedRBPF(cfg, [np.random.default_rng(7)])


def test_with_every_link_each_robot_runs_an_exact_rbpf_on_every_range():
    """Robot k's filter equals a central RBPF with robot k's generator fed the same data."""
    k = 3
    cfg, dec = _filters(k)
    central = BatchedRBPF(cfg.replace(decentralised=False), [np.random.default_rng(7).spawn(k)[1]])
    rng = np.random.default_rng(0)
    for _ in range(6):
        c = rng.normal(size=(1, k, 2))
        c /= np.linalg.norm(c, axis=-1, keepdims=True)
        z_src, z_rr = rng.uniform(90, 140, (1, k)), rng.uniform(3, 9, (1, 3))
        dec._predict(c)
        central._predict(c)
        dec._update(z_src, z_rr)
        central._update(z_src, z_rr)
    np.testing.assert_array_equal(dec.inner._robot_particles[1], central._robot_particles[0])
    np.testing.assert_array_equal(dec.inner.log_source_weights[1], central.log_source_weights[0])


def test_the_move_that_stops_a_robot_is_predicted():
    """The true stop rule flags a robot stopped after the move that took it within the
    radius: every filter still moves it by that control (robot k's equals the central RBPF
    on robot k's generator through the stop, with every link)."""
    k = 3
    cfg, dec = _filters(k)
    centrals = [BatchedRBPF(cfg.replace(decentralised=False), [g]) for g in np.random.default_rng(7).spawn(k)]
    rng = np.random.default_rng(0)
    for t in range(6):
        c = rng.normal(size=(1, k, 2))
        c /= np.linalg.norm(c, axis=-1, keepdims=True)
        if t > 3:
            c[0, 0] = 0.0  # robot 0 stands still once stopped
        if t == 3:
            dec.stopped = np.array([[True, False, False]])  # this move took robot 0 within the radius
        z_src, z_rr = rng.uniform(90, 140, (1, k)), rng.uniform(3, 9, (1, 3))
        dec._predict(c)
        dec._update(z_src, z_rr)
        for central in centrals:
            central._predict(c)
            central._update(z_src, z_rr)
    for robot, central in enumerate(centrals):
        np.testing.assert_array_equal(dec.inner._robot_particles[robot], central._robot_particles[0])


def test_the_directions_of_an_env_starting_a_new_episode_are_ignored():
    """BatchedCore.step ignores the directions of the envs it resets: they must not reach
    the new episode's filters as 'the last control heard' (robots 5 m apart, 5.5 m radius:
    heard on the reset cycle, out of range after)."""
    from slass_env.task.batched_core import BatchedCore

    cfg = SLASSConfig(num_robots=3, decentralised=True, communication_radius=5.5, source_position=(20.0, 20.0), **SMALL)
    runs = []
    for junk in (0.0, 1.0):
        core = BatchedCore(cfg, 2)
        core.reset([np.random.default_rng(s) for s in (0, 1)])
        d = np.ones((2, 3, 2))
        core.step(d)
        d_reset = d.copy()
        d_reset[0] = junk
        core.step(d_reset, reset=[0], rngs=[np.random.default_rng(5)])
        spread = np.array([[[-1.0, -1.0], [1.0, -0.2], [-0.2, 1.0]]] * 2)
        for _ in range(3):
            core.step(spread)
        runs.append(core.belief)
    a, b = runs
    np.testing.assert_array_equal(a.known_controls, b.known_controls)
    np.testing.assert_array_equal(a.inner._robot_particles, b.inner._robot_particles)


def test_vector_env_belief_view_and_rendering_on_a_decentralised_config():
    from slass_env.envs.vector_env import SLASSVectorEnv

    cfg = SLASSConfig(num_robots=3, decentralised=True, communication_radius=20.0, **SMALL)
    venv = SLASSVectorEnv(config=cfg, num_envs=2)
    venv.reset(seed=0)
    venv.step(np.ones((2, 6), dtype=np.float32))
    b = venv.belief(1)
    assert isinstance(b, DecentralisedBelief)
    np.testing.assert_array_equal(b.robot_estimate()[0], venv.core.estimates()[0][1])
    np.testing.assert_array_equal(b.source_estimate()[0], venv.core.estimates()[2][1])
    env = SLASSEnv(config=cfg.replace(num_robots=2), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_a_robot_never_uses_ranges_it_did_not_receive():
    k = 3
    runs = []
    for other_range in (100.0, 130.0):
        cfg, dec = _filters(k)
        dec.heard = np.eye(k, dtype=bool)[None]  # nobody hears anybody
        for _ in range(3):
            c = np.tile([[1.0, 0.0]], (1, k, 1))
            dec._predict(c)
            dec._update(np.array([[110.0, other_range, other_range]]), np.array([[5.0, 5.0, 5.0]]))
        runs.append(dec)
    a, b = runs
    # robot 0 never heard robots 1, 2 (whose source ranges differ between the runs)
    np.testing.assert_array_equal(a.inner._robot_particles[0], b.inner._robot_particles[0])
    np.testing.assert_array_equal(a.inner.source_view(0), b.inner.source_view(0))
    assert not np.array_equal(a.inner.source_view(1), b.inner.source_view(1))  # robot 1 used its own
    # and with no partner heard, its own pair ranges are not used: unheard robots spread widely
    _, cov = a.robot_view(0, 0).robot_estimate()
    assert np.sqrt(cov[1, 0, 0]) > 1.0 > np.sqrt(cov[0, 0, 0])


def test_hearing_a_robot_after_a_gap_adopts_its_own_estimate():
    k = 2
    cfg, dec = _filters(k)
    dec.heard = np.eye(k, dtype=bool)[None]
    for _ in range(20):
        dec._predict(np.tile([[0.0, 1.0]], (1, k, 1)))
        dec._update(np.array([[120.0, 120.0]]), np.array([[5.0]]))

    def spread(viewer, robot):
        return np.sqrt(np.trace(dec.robot_view(0, viewer).robot_estimate()[1][robot]) / 2)

    assert spread(0, 1) > 2 * spread(1, 1) + 0.5 and dec.adoptions[0, 0] == 0
    dec.heard = np.ones((1, k, k), dtype=bool)
    dec._predict(np.tile([[0.0, 1.0]], (1, k, 1)))
    assert dec.adoptions[0, 0] == 1
    assert spread(0, 1) < 1.5 * spread(1, 1) + 0.05
    mean_own = dec.robot_view(0, 1).robot_estimate()[0][1]
    assert np.linalg.norm(dec.robot_view(0, 0).robot_estimate()[0][1] - mean_own) < 0.5


def test_same_seed_same_episode_with_losses_and_the_gym_view():
    cfg = SLASSConfig(num_robots=3, decentralised=True, message_dropout=0.3, communication_radius=40.0, **SMALL)
    a = run_episode(cfg.replace(max_cycles=25), make("mi"), seed=3)
    b = run_episode(cfg.replace(max_cycles=25), make("mi"), seed=3)
    np.testing.assert_array_equal(np.array(a.true_positions), np.array(b.true_positions))
    np.testing.assert_array_equal(np.array(a.source_estimates), np.array(b.source_estimates))
    env = SLASSEnv(config=cfg)
    obs, _ = env.reset(seed=0)
    assert isinstance(env.unwrapped.core.belief, DecentralisedBelief)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    links = env.unwrapped.core.world.heard
    assert links.shape == (3, 3) and links.diagonal().all()


@pytest.mark.parametrize("fields", [{}, {"message_dropout": 0.3, "communication_radius": 25.0}])
def test_batched_equals_sync_decentralised_over_episodes_with_autoreset(fields):
    batched, sync = make_pair(
        3, num_robots=2, decentralised=True, source_position=(20.0, 20.0), stop_radius=8.0, max_cycles=14, **fields
    )
    assert run_side_by_side(batched, sync, 2, steps=30, seed=1) >= 3


def test_each_agent_observes_its_own_belief():
    cfg = SLASSConfig(num_robots=3, decentralised=True, communication_radius=20.0, **SMALL)
    env = parallel_env(config=cfg)
    obs, _ = env.reset(seed=2)
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    rng = np.random.default_rng(0)
    for _ in range(8):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o)
    builder = core.obs_builder
    for k, agent in enumerate(env.agents):
        own = core.belief.robot_belief(k)
        est = [x[None] for x in (*own.robot_estimate(), *own.source_estimate())]
        stopped = core.belief.known_stopped[k].copy()
        stopped[k] = core.world.stopped[k]
        want = builder.per_agent_batch(
            est, core.source_ranges[None], core.robot_ranges[None], stopped[None], [core.world.cycle]
        )[0, k]
        np.testing.assert_allclose(obs[agent], want, atol=1e-6)
    # the agents' views differ (they are not the central belief)
    assert not np.allclose(obs[env.agents[0]][:2], obs[env.agents[1]][:2])


def test_project_one_moves_only_that_robot():
    pos = np.array([[0.0, 0.0], [4.5, 0.0], [0.0, 20.0]])
    c = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    out, ok = project_one(pos, c, 0, np.array([4.0, 5.0, 4.0]), 1.0)
    assert ok
    np.testing.assert_array_equal(out[1:], c[1:])
    assert np.linalg.norm(pos[0] + out[0] - pos[1] - out[1]) >= 5.0
    assert np.isclose(np.linalg.norm(out[0]), 1.0)


@pytest.mark.parametrize("fields", [{}, {"communication_radius": 30.0, "message_dropout": 0.2}])
def test_decentralised_mi_reaches_the_source(fields):
    cfg = SLASSConfig(num_robots=2, decentralised=True, **fields)
    rec = run_episode(cfg, make("mi"), seed=1)
    assert rec.success and rec.source_error[-1] < 6.0


def test_belief_stop_rule_reads_each_robots_own_belief():
    cfg = SLASSConfig(num_robots=2, decentralised=True, stop_rule="belief", **SMALL)
    env = SLASSEnv(config=cfg)
    env.reset(seed=0)
    core = env.unwrapped.core
    p = core.batch.belief.stop_probabilities()
    for k in range(2):
        own = core.belief.robot_belief(k)
        assert p[0, k] == own.stop_probability()[k]
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["stop_probability"].shape == (2,)
