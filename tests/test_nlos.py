"""NLOS faults in the world (``nlos_probability``, ``nlos_bias_max``) and the filters' robust
likelihood (``likelihood="robust"``): validation, the paper's model untouched by the
defaults, the biases' statistics, the robust filter against a 30 m outlier, and the same
episodes in the single, vector and PettingZoo envs."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from helpers import SMALL
from test_env_equivalence import assert_worlds_agree
from test_vector_env import make_pair, run_side_by_side

import slass_env
from slass_env import RBPF, SLASSConfig, TwoStageFilter, World
from slass_env.belief.likelihood import RobustLikelihood, range_terms, robust_range_terms
from slass_env.model import RangeModel

NLOS = dict(nlos_probability=0.2, likelihood="robust")


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "field, value",
    [
        ("nlos_probability", -0.1),
        ("nlos_probability", 1.5),
        ("nlos_probability", math.nan),
        ("nlos_probability", math.inf),
        ("nlos_probability", "0.1"),
        ("nlos_probability", True),
        ("nlos_bias_max", -1.0),
        ("nlos_bias_max", math.inf),
        ("nlos_bias_max", None),
        ("likelihood", "cauchy"),
        ("likelihood", 1),
        ("robust_outlier_weight", -0.01),
        ("robust_outlier_weight", 1.0),
        ("robust_outlier_weight", math.nan),
        ("robust_outlier_range", 0.0),
        ("robust_outlier_range", -30.0),
        ("robust_outlier_range", math.inf),
    ],
)
def test_bad_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SLASSConfig(**{field: value})


def test_defaults_and_valid_values():
    c = SLASSConfig()
    assert (c.nlos_probability, c.nlos_bias_max, c.likelihood) == (0.0, 30.0, "gaussian")
    assert (c.robust_outlier_weight, c.robust_outlier_range) == (0.1, 30.0)
    for p in (0, 0.5, 1):
        assert SLASSConfig(nlos_probability=p).nlos_probability == float(p)
    SLASSConfig(nlos_bias_max=0.0, likelihood="robust", robust_outlier_weight=0.0, robust_outlier_range=1e-3)
    assert RobustLikelihood.from_config(c) is None
    assert RobustLikelihood.from_config(c.replace(likelihood="robust")) == (0.1, 30.0)


# ----------------------------------------------------------------------------- the paper's model untouched
def test_the_default_world_makes_and_draws_nothing_extra():
    """p = 0: no NLOS generator; the ranges are eq. (1) on the measurement stream alone."""
    cfg = SLASSConfig(num_robots=3)
    w = World(cfg, np.random.default_rng(1), np.random.default_rng(2))
    assert w.nlos_rng is None
    twin = np.random.default_rng(1)
    for _ in range(3):
        z_src, z_rr = w.measure()
        r = np.concatenate([w.distances_to_source(), w.pair_distances()])
        mean, var = cfg.range_model.mean_variance(r)
        np.testing.assert_array_equal(np.concatenate([z_src, z_rr]), mean + np.sqrt(var) * twin.standard_normal(6))
    assert not w.nlos_bias.any()


def test_explicit_defaults_and_unused_robust_fields_change_no_episode():
    """``likelihood="gaussian"`` ignores the robust fields; ``nlos_probability=0`` is the default."""
    kw = dict(num_robots=2, **SMALL, max_cycles=12)
    runs = []
    for extra in ({}, dict(nlos_probability=0.0, nlos_bias_max=5.0, robust_outlier_weight=0.4)):
        env = gym.make("SLASS-v0", **kw, **extra)
        obs, _ = env.reset(seed=3)
        seen = [obs]
        for a in np.random.default_rng(0).uniform(-1, 1, (12, 4)).astype(np.float32):
            seen.append(env.step(a)[0])
        runs.append(np.stack(seen))
    np.testing.assert_array_equal(*runs)


# ----------------------------------------------------------------------------- NLOS statistics
def _world(p, b=30.0, k=3, seed=7):
    cfg = SLASSConfig(num_robots=k, nlos_probability=p, nlos_bias_max=b)
    return World(cfg, np.random.default_rng(seed), np.random.default_rng(seed + 1))


def test_nlos_biases_fraction_range_and_the_gaussian_noise_kept():
    p, b, cycles = 0.2, 30.0, 4000
    clean, faulty = _world(0.0), _world(p, b)
    biases = np.empty((cycles, 6))
    for t in range(cycles):
        z0 = np.concatenate(clean.measure())
        z = np.concatenate(faulty.measure())
        biases[t] = faulty.nlos_bias
        np.testing.assert_allclose(z - faulty.nlos_bias, z0, rtol=0, atol=1e-9)  # the same eq. (1) noise
        assert np.array_equal(z[faulty.nlos_bias == 0], z0[faulty.nlos_bias == 0])
    hit = biases > 0
    se = math.sqrt(p * (1 - p) / hit.size)
    assert abs(hit.mean() - p) < 4 * se
    for col in hit.T:  # every range, source and pair alike
        assert abs(col.mean() - p) < 4 * math.sqrt(p * (1 - p) / cycles)
    assert biases.min() >= 0 and biases.max() < b
    assert abs(biases[hit].mean() - b / 2) < 4 * b / math.sqrt(12 * hit.sum())
    assert abs(np.corrcoef(hit[:, 0], hit[:, 1])[0, 1]) < 0.05  # independent ranges


def test_nlos_ranges_are_nested_in_p_and_p_one_biases_every_range():
    low, high, every = _world(0.05), _world(0.2), _world(1.0)
    for _ in range(200):
        low.measure(), high.measure(), every.measure()
        assert np.all(high.nlos_bias[low.nlos_bias > 0] == low.nlos_bias[low.nlos_bias > 0])
        assert every.nlos_bias.all()
    zero_bias = _world(0.5, b=0.0)
    clean = _world(0.0)
    for _ in range(5):
        np.testing.assert_array_equal(np.concatenate(zero_bias.measure()), np.concatenate(clean.measure()))


# ----------------------------------------------------------------------------- the robust likelihood
def test_robust_density_integrates_to_one_and_bounds_an_outlier():
    model, robust = RangeModel(), RobustLikelihood(0.1, 30.0)
    z = np.linspace(-60.0, 260.0, 320_001)
    for r in (0.0, 1.0, 100.0):
        dens = np.exp(-0.5 * (robust_range_terms(z, np.full_like(z, r), model, robust) + math.log(2 * math.pi)))
        assert abs(np.trapezoid(dens, z) - 1.0) < 1e-6
    r = np.full(3, 100.0)
    z = np.array([100.0, 130.0, 1e4])
    log_var, d2 = range_terms(z, r, model)
    gauss, rob = (log_var + d2) / 2, robust_range_terms(z, r, model, robust) / 2
    assert gauss[1] - gauss[0] > 40 and rob[1] - rob[0] < 5  # a 30 m NLOS range: 45 nats against 4
    assert np.isfinite(rob[2])  # beyond the outlier range the Gaussian tail, no underflow to -inf
    np.testing.assert_array_equal(robust_range_terms(z, r, model, RobustLikelihood(0.0, 30.0)), log_var + d2)


def _outlier_shift(likelihood, belief, seed):
    """How far one 30 m too long source range moves the source estimate, after 100 cycles."""
    cfg = SLASSConfig.paper(2, likelihood=likelihood, num_robot_particles=60, num_source_particles=60)
    ss = np.random.SeedSequence(seed).spawn(3)
    w = World(cfg, np.random.default_rng(ss[0]), np.random.default_rng(ss[1]))
    b = belief(cfg, rng=np.random.default_rng(ss[2]))
    b.update(*w.measure())
    for _ in range(100):
        c = w.controls_from_directions(w.source_position - w.robot_positions)
        w.move(c)
        b.predict(c)
        b.update(*w.measure())
    before = b.source_estimate()[0].copy()
    z_src, z_rr = w.measure()
    b.update(z_src + np.array([30.0, 0.0]), z_rr)
    return float(np.linalg.norm(b.source_estimate()[0] - before))


@pytest.mark.parametrize("belief", [RBPF, TwoStageFilter])
def test_the_robust_filter_is_far_less_thrown_off_by_a_30_m_outlier(belief):
    gauss = np.mean([_outlier_shift("gaussian", belief, s) for s in range(4)])
    robust = np.mean([_outlier_shift("robust", belief, s) for s in range(4)])
    assert gauss > 3.0, gauss
    assert robust < 0.25 * gauss and robust < 1.5, (robust, gauss)


# ----------------------------------------------------------------------------- the envs agree
@pytest.mark.parametrize("belief", ["rbpf", "two_stage"])
def test_vector_env_equals_single_envs_with_nlos_and_robust(belief):
    kw = dict(num_robots=2, belief=belief, source_position=(20.0, 20.0), stop_radius=8.0, **NLOS)
    batched, sync = make_pair(3, **kw)
    assert run_side_by_side(batched, sync, 2, steps=40, seed=4) >= 3
    assert batched.unwrapped.core.world.nlos_bias.any()


def test_gym_and_pettingzoo_and_reruns_agree_with_nlos_and_robust():
    cfg = dict(num_robots=3, max_cycles=15, **SMALL, **NLOS)
    genv, penv = gym.make("SLASS-v0", **cfg), slass_env.parallel_env(**cfg)
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 6)).astype(np.float32)
    trajectories = []
    for _ in range(2):
        genv.reset(seed=9)
        penv.reset(seed=9)
        seen = []
        for a in actions:
            g_obs = genv.step(a)[0]
            penv.step({f"robot_{i}": a[2 * i : 2 * i + 2] for i in range(3)})
            assert_worlds_agree(genv.unwrapped, penv)
            seen.append(g_obs)
        trajectories.append(np.stack(seen))
    np.testing.assert_array_equal(*trajectories)
    clean = gym.make("SLASS-v0", **{**cfg, "nlos_probability": 0.0})
    clean.reset(seed=9)
    assert not np.array_equal(clean.step(actions[0])[0], trajectories[0][0])  # the faults do reach the env
