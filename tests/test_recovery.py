"""Source recovery (``SLASSConfig(source_recovery=True)``, beyond the paper): validation, the
defaults untouched bit for bit, a constructed run-away belief detected and recovered, no
firing on healthy paper episodes, the same episode in the single and the vector env."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from slass_env import RBPF, SLASSConfig, TwoStageFilter
from slass_env.belief import recovery
from slass_env.model.range_model import measure
from slass_lab.experiments import trajectory_hash


@pytest.mark.parametrize(
    "name, value",
    [
        ("source_recovery", 1),
        ("source_recovery", "yes"),
        ("recovery_threshold", 0.0),
        ("recovery_threshold", -1.0),
        ("recovery_threshold", math.nan),
        ("recovery_patience", 0),
        ("recovery_patience", 2.5),
        ("recovery_patience", True),
        ("recovery_fraction", 0.0),
        ("recovery_fraction", 1.5),
        ("recovery_fraction", math.inf),
    ],
)
def test_bad_recovery_fields_name_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        SLASSConfig(**{name: value})


def test_defaults_are_off():
    c = SLASSConfig()
    assert c.source_recovery is False
    assert (c.recovery_threshold, c.recovery_patience, c.recovery_fraction) == (9.0, 5, 0.2)
    SLASSConfig(source_recovery=True, recovery_threshold=1e-3, recovery_patience=1, recovery_fraction=1.0)


def test_recovery_that_never_fires_leaves_every_trajectory_bit_identical():
    """On, with a threshold no cycle reaches: the very hashes of recovery off (the default)."""
    never = {"source_recovery": True, "recovery_threshold": 1e6}
    for route in (trajectory_hash.vector_route, trajectory_hash.pettingzoo_route):
        assert route(never) == route({})
    assert trajectory_hash.vector_route({"source_recovery": False}) == trajectory_hash.vector_route({})


def _run_away(cls, belief, cycles, seed=1):
    """A belief whose source particles all sit 200 m from the true source, then true ranges,
    robots moving apart (robot 0 north, robot 1 east). Returns (errors, recoveries) per cycle."""
    cfg = SLASSConfig.paper(2, source_recovery=True, belief=belief)
    f = cls(cfg, rng=seed)
    src = cfg.source_array
    bad = np.array([-60.0, -20.0])  # 200 m from (100, 100)
    view = f._batch.source_view(0)
    view[:] = bad + np.random.default_rng(0).normal(0.0, 0.3, view.shape)
    f._batch._estimates = {}
    rng = np.random.default_rng(seed + 100)
    pos = cfg.starts_array.copy()
    controls = np.array([[0.0, 1.0], [1.0, 0.0]])
    errors, fired = [], []
    for _ in range(cycles):
        zs, zr = measure(pos, src, cfg.range_model, rng)
        f.update(zs, zr)
        errors.append(float(np.linalg.norm(f.source_estimate()[0] - src)))
        fired.append(f.health.recoveries)
        f.predict(controls)
        pos = pos + controls
    return np.array(errors), np.array(fired)


@pytest.mark.parametrize("cls, belief", [(RBPF, "rbpf"), (TwoStageFilter, "two_stage")])
def test_a_run_away_belief_is_detected_and_recovered(cls, belief):
    errors, fired = _run_away(cls, belief, 40)
    assert fired[3] == 0 and fired[4] >= 1  # patience 5: fires on the 5th inconsistent cycle
    assert errors[3] > 190
    assert errors[-1] < 10.0, errors


def test_without_recovery_the_run_away_belief_stays_away():
    cfg = SLASSConfig.paper(2)
    f = RBPF(cfg, rng=1)
    f._batch.source_view(0)[:] = np.array([-60.0, -20.0])
    f._batch._estimates = {}
    rng, pos = np.random.default_rng(101), cfg.starts_array.copy()
    for _ in range(40):
        f.update(*measure(pos, cfg.source_array, cfg.range_model, rng))
        f.predict(np.array([[0.0, 1.0], [1.0, 0.0]]))
        pos = pos + np.array([[0.0, 1.0], [1.0, 0.0]])
    assert np.linalg.norm(f.source_estimate()[0] - cfg.source_array) > 150
    assert f.health.recoveries == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_false_alarm_on_healthy_paper_episodes(seed):
    from policies import make
    from policies.rollout import run_episode

    cfg = SLASSConfig.paper(2, source_recovery=True, max_cycles=200)
    rec = run_episode(cfg, make("mi"), seed)
    assert rec.success
    assert rec.filter_health["recoveries"] == 0


def test_inject_keeps_the_weights_normalised_and_replaces_the_lightest():
    rng = np.random.default_rng(0)
    particles = rng.normal(size=(3, 10, 2))
    log_w = np.log(rng.dirichlet(np.ones(10), size=3))
    lightest = np.argsort(log_w, axis=1, kind="stable")[:, :2]
    pts = np.arange(12.0).reshape(6, 2) + 1000.0
    recovery.inject(particles, log_w, pts, 2)
    np.testing.assert_allclose(np.exp(log_w).sum(axis=1), 1.0)
    for r in range(3):
        np.testing.assert_array_equal(particles[r, lightest[r]], pts[2 * r : 2 * r + 2])
        np.testing.assert_allclose(np.exp(log_w[r, lightest[r]]).sum(), 0.2)


def test_points_lie_where_the_ranges_put_the_source():
    cfg = SLASSConfig.paper(2)
    model = cfg.range_model
    robots = np.array([[0.0, 0.0], [60.0, 0.0]])
    src = np.array([100.0, 100.0])
    z = np.linalg.norm(robots - src, axis=1)
    pts = recovery.range_posterior_points(
        np.random.default_rng(0), z, np.ones(2, bool), robots, np.zeros((2, 2, 2)), model, cfg.area, 500
    )
    assert pts.shape == (500, 2)
    assert np.all((pts >= 0) & (pts <= 150))
    # both circles meet at (100, 100) and at its mirror (100, -100), outside the area
    assert np.median(np.linalg.norm(pts - src, axis=1)) < 8.0
    assert (
        recovery.range_posterior_points(
            np.random.default_rng(0), z, np.zeros(2, bool), robots, np.zeros((2, 2, 2)), model, cfg.area, 5
        )
        is None
    )


def test_single_env_equals_vector_env_with_recovery_firing():
    """A hair-trigger recovery fires often; the vector env and N single envs still agree bit for bit."""
    from test_vector_env import assert_info_equal, make_pair, seeking_actions

    kw = dict(num_robots=2, source_recovery=True, recovery_threshold=0.5, recovery_patience=1)
    kw.update(source_position=(20.0, 20.0), stop_radius=8.0)
    batched, sync = make_pair(3, **kw)
    ob, _ = batched.reset(seed=0)
    np.testing.assert_array_equal(ob, sync.reset(seed=0)[0])
    rng, fired = np.random.default_rng(1), 0
    for _ in range(30):
        a = seeking_actions(batched, rng, 2)
        rb, rs = batched.step(a), sync.step(a)
        for x, y in zip(rb[:4], rs[:4]):
            np.testing.assert_array_equal(x, y)
        assert_info_equal(rb[4], rs[4])
        fired = max(fired, int(rb[4]["filter_recoveries"].max()))
    assert fired > 0
    batched.close()
    sync.close()


def test_single_env_seeded_episode_repeats_with_recovery():
    env = gym.make(
        "SLASS-v0",
        num_robots=2,
        num_robot_particles=12,
        num_source_particles=10,
        max_cycles=30,
        source_recovery=True,
        recovery_threshold=0.5,
        recovery_patience=1,
    )
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=4)
        rng, out = np.random.default_rng(0), [obs]
        for _ in range(30):
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            out.append(obs)
            if term or trunc:
                break
        runs.append((np.stack(out), info["filter_recoveries"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] > 0
