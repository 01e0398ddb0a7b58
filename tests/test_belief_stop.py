"""The belief-based stop rule (``SLASSConfig(stop_rule="belief")``): its config fields, the
stop probability P_k against a brute-force loop over the particles, the stop exactly when
P_k >= stop_confidence, honest success after a false stop, and the three envs and the
policies' view agreeing on it. (The default rule's trajectories are unchanged: the
trajectory hash, run by hand, and the envs' existing tests.)"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from policies.base import Decision
from slass_env import SLASSConfig
from slass_env.belief.batch import as_rng
from slass_env.belief.looped import LoopedBatch
from slass_env.belief.rbpf import RBPF, BatchedRBPF
from slass_env.belief.stopping import stop_probability
from slass_env.belief.two_stage import BatchedTwoStage, TwoStageFilter
from slass_env.model.world import BatchedWorld

SMALL = dict(num_robot_particles=12, num_source_particles=10)
NEAR = dict(source_position=(20.0, 20.0), max_cycles=60, **SMALL)


# ---------------------------------------------------------------------- config
def test_defaults_are_the_papers_rule():
    cfg = SLASSConfig()
    assert cfg.stop_rule == "true" and cfg.stop_confidence == 0.9
    assert SLASSConfig(stop_rule="belief", stop_confidence=0.5).stop_confidence == 0.5
    assert SLASSConfig.from_kwargs(**SLASSConfig(stop_rule="belief").to_dict()).stop_rule == "belief"


@pytest.mark.parametrize("bad", ["truth", "Belief", "", 1, None])
def test_an_unknown_stop_rule_is_refused_naming_the_field_and_the_options(bad):
    with pytest.raises(ValueError, match=r"stop_rule must be one of \('true', 'belief'\)"):
        SLASSConfig(stop_rule=bad)


@pytest.mark.parametrize("bad", [0, 0.0, 1, 1.0, 1.5, -0.1, math.nan, math.inf, "0.9", True, None])
def test_a_confidence_outside_the_open_unit_interval_is_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match="stop_confidence"):
        SLASSConfig(stop_rule="belief", stop_confidence=bad)


# ---------------------------------------------------------------------- the probability
def brute_force(robots, robot_w, sources, source_w, radius):
    """P_k = sum_i w^(i) sum_j w^(i,j) [||x_k^(i) - x0^(i,j)|| <= r], one particle at a time."""
    k = robots.shape[1]
    p = np.zeros(k)
    for kk in range(k):
        for i in range(robots.shape[0]):
            inner = 0.0
            for j in range(sources.shape[1]):
                dx, dy = robots[i, kk] - sources[i, j]
                if math.hypot(dx, dy) <= radius:
                    inner += source_w[i, j]
            p[kk] += robot_w[i] * inner
    return p


def weighted_belief(cls, config, seed):
    """A belief after a few cycles, with random (normalised) weights at both levels."""
    b = cls(config, seed)
    rng = np.random.default_rng(seed + 100)
    k = config.num_robots
    for _ in range(3):
        b.predict(np.tile([[1.0, 0.0]], (k, 1)))
        b.update(rng.uniform(20, 120, k), rng.uniform(2, 8, k * (k - 1) // 2))
    lw = rng.normal(0, 1, b.log_robot_weights.shape)
    b.log_robot_weights = lw - np.logaddexp.reduce(lw)
    ls = rng.normal(0, 1, b.log_source_weights.shape)
    b.log_source_weights = ls - np.logaddexp.reduce(ls, axis=-1, keepdims=True)
    return b


@pytest.mark.parametrize("k", [1, 2, 3])
def test_rbpf_stop_probability_is_the_sum_over_its_particles(k):
    cfg = SLASSConfig(num_robots=k, num_robot_particles=7, num_source_particles=9, resample_threshold=0.0)
    b = weighted_belief(RBPF, cfg, seed=k)
    x, w, x0, w0 = b.robot_particles, b.robot_weights, b.source_particles, b.source_weights
    assert x0.shape == (7, 9, 2) and not np.allclose(w, w[0])
    for radius in (5.0, 40.0, 80.0, 130.0):
        want = brute_force(x, w, x0, w0, radius)
        assert 0 < want.max() < 1 or radius == 5.0
        np.testing.assert_allclose(b.stop_probability(radius), want, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(stop_probability(x[None], w[None], x0[None], w0[None], radius)[0], want, rtol=1e-12)
    np.testing.assert_array_equal(b.stop_probability(), b.stop_probability(cfg.stop_radius))
    np.testing.assert_allclose(b.stop_probability(1e4), 1.0, rtol=1e-12)  # every hypothesis is within 10 km


def test_two_stage_stop_probability_is_the_sum_over_its_source_hypotheses():
    """The two-stage belief's one robot hypothesis is its stage-1 estimate (source_hypotheses)."""
    cfg = SLASSConfig(num_robots=2, num_robot_particles=5, num_source_particles=6, resample_threshold=0.0)
    b = weighted_belief(TwoStageFilter, cfg, seed=4)
    x, w, x0, w0 = b.source_hypotheses()
    assert x.shape == (1, 2, 2) and x0.shape == (1, 30, 2)
    for radius in (30.0, 70.0, 110.0):
        np.testing.assert_allclose(b.stop_probability(radius), brute_force(x, w, x0, w0, radius), rtol=1e-12)


@pytest.mark.parametrize("batched_cls,single_cls", [(BatchedRBPF, RBPF), (BatchedTwoStage, TwoStageFilter)])
def test_batched_stop_probabilities_are_each_envs_own_bit_for_bit(batched_cls, single_cls):
    cfg = SLASSConfig(num_robots=2, **SMALL)
    batch = batched_cls(cfg, [as_rng(s) for s in (1, 2, 3)])
    singles = [single_cls(cfg, s) for s in (1, 2, 3)]
    rng = np.random.default_rng(0)
    for _ in range(4):
        c = rng.normal(0, 1, (3, 2, 2))
        z_src, z_rr = rng.uniform(20, 120, (3, 2)), rng.uniform(2, 8, (3, 1))
        batch.predict(c)
        batch.update(z_src, z_rr)
        for n, s in enumerate(singles):
            s.predict(c[n])
            s.update(z_src[n], z_rr[n])
    p = batch.stop_probabilities(60.0)
    assert p.shape == (3, 2)
    for n, s in enumerate(singles):
        np.testing.assert_array_equal(p[n], s.stop_probability(60.0))
        np.testing.assert_array_equal(p[n], single_cls.view(batch, n).stop_probability(60.0))


class Hypotheses:
    """A belief without ``stop_probability``: the looped batch sums its source_hypotheses."""

    def __init__(self, config, rng=None, *, robot_starts=None):
        self.inner = RBPF(config, rng, robot_starts=robot_starts)

    def source_hypotheses(self):
        return self.inner.source_hypotheses()


def test_a_belief_without_the_method_gets_the_sum_over_its_source_hypotheses():
    cfg = SLASSConfig(num_robots=2, **SMALL)
    looped = LoopedBatch(Hypotheses, cfg, [as_rng(s) for s in (5, 6)])
    want = np.stack([RBPF(cfg, s).stop_probability(70.0) for s in (5, 6)])
    np.testing.assert_allclose(looped.stop_probabilities(70.0), want, rtol=1e-12)


# ---------------------------------------------------------------------- the world and the task
def test_a_belief_stop_outside_the_radius_is_no_success():
    cfg = SLASSConfig(num_robots=2, stop_rule="belief", **NEAR)
    rng = np.random.default_rng
    w = BatchedWorld(cfg, [rng(0), rng(1)], [rng(2), rng(3)], [None, None])
    assert not w.stopped.any()  # the belief rule starts nobody stopped, the world applies no rule
    w.move(np.ones((2, 2, 2)))
    assert not w.stopped.any()
    w.robot_positions[0] = (19.0, 21.0), (22.0, 18.0)  # env 0: both within 5 m; env 1: 27 m away
    w.stop(np.ones((2, 2), dtype=bool))
    np.testing.assert_array_equal(w.all_stopped, [True, True])
    np.testing.assert_array_equal(w.success, [True, False])


def seek(u):
    d = u.true_source_position - u.true_robot_positions
    return (d / 50.0).ravel().astype(np.float32)


@pytest.mark.parametrize("k,belief,confidence", [(1, "rbpf", 0.9), (2, "rbpf", 0.5), (3, "two_stage", 0.9)])
def test_a_robot_stops_exactly_when_its_probability_reaches_the_confidence(k, belief, confidence):
    env = gym.make("SLASS-v0", num_robots=k, belief=belief, stop_rule="belief", stop_confidence=confidence, **NEAR)
    u = env.unwrapped
    stops = 0
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        assert not info["stopped"].any()
        np.testing.assert_array_equal(info["stop_probability"], u.belief.stop_probability())
        done = False
        while not done:
            before, pos = info["stopped"], u.true_robot_positions
            _, reward, term, trunc, info = env.step(seek(u))
            done = term or trunc
            p = info["stop_probability"]
            np.testing.assert_array_equal(p, u.belief.stop_probability())  # after this cycle's update
            np.testing.assert_array_equal(info["stopped"], before | (p >= confidence))
            np.testing.assert_array_equal(u.true_robot_positions[before], pos[before])  # stopped for good
            np.testing.assert_array_equal(Decision.from_env(env).stopped, info["stopped"])
            stops += int(np.sum(info["stopped"] & ~before))
            assert term == bool(info["stopped"].all())
        assert info["success"] == (term and bool(np.all(info["distances"] <= u.config.stop_radius)))
        assert info["is_success"] == info["success"]
    assert stops >= k


def test_a_false_stop_ends_the_episode_as_a_failure():
    """K = 1, confidence 0.001: the robot stops as soon as a sliver of the belief is within
    5 m; in seed 1 that is 6.4 m from the true source."""
    env = gym.make("SLASS-v0", num_robots=1, stop_rule="belief", stop_confidence=0.001, **NEAR)
    u = env.unwrapped
    _, info = env.reset(seed=1)
    rewards, term, trunc = [], False, False
    while not (term or trunc):
        _, r, term, trunc, info = env.step(seek(u))
        rewards.append(r)
    assert term and not trunc and info["stopped"].all()
    assert info["distances"][0] > u.config.stop_radius
    assert not info["success"] and not info["is_success"]
    assert max(rewards) < u.config.reward_success  # no success bonus
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(seek(u))
    # the true rule on the same seed keeps going and succeeds
    env = gym.make("SLASS-v0", num_robots=1, **NEAR)
    u = env.unwrapped
    env.reset(seed=1)
    term = trunc = False
    while not (term or trunc):
        _, r, term, trunc, info = env.step(seek(u))
    assert term and info["is_success"] and "stop_probability" not in info and r > u.config.reward_success / 2


def test_run_episode_records_the_honest_success():
    from policies import make
    from policies.rollout import run_episode

    cfg = SLASSConfig(num_robots=1, stop_rule="belief", stop_confidence=0.001, **NEAR)
    for seed in range(4):
        rec = run_episode(cfg, make("flocking"), seed)
        final = np.asarray(rec.distances[-1])
        assert rec.success == bool(np.all(final <= cfg.stop_radius)) or rec.cycles == cfg.max_cycles
