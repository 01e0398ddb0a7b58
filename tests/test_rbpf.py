"""The fast RBPF (eq. 6-9) against a plain reference, its convergence, validation, numerical
faults, resampling, the two-stage benchmark filter and memory use."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import stats

import slass_env.belief.rbpf as rbpf_module
import slass_env.belief.two_stage as two_stage_module
from slass_env import RBPF, SLASSConfig, TwoStageFilter, World
from slass_env.belief.resampling import effective_sample_size, systematic_resample, systematic_resample_rows
from slass_env.model import RangeModel, pair_indices

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from slass_env.belief.reference import ReferenceRBPF  # noqa: E402

HYP = settings(max_examples=60, deadline=None)
FILTERS = [RBPF, TwoStageFilter]


# ================================================================ helpers
def small_config(k=2, m_r=30, m_s=30, **kw):
    return SLASSConfig.paper(k, num_robot_particles=m_r, num_source_particles=m_s, **kw)


def spread_directions(k):
    """Fan the robots out (80 deg ... 10 deg from the x axis) before they head for the source."""
    ang = np.radians(np.linspace(80.0, 10.0, k)) if k > 1 else np.radians([45.0])
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def simulate(cfg, seed, n_cycles, spread=25):
    """A logged episode with scripted controls: ``spread`` cycles fanning out, then straight
    at the true source (the stop rule applies). Returns ``(log, truth, source)`` where
    ``log[0] = (None, z_src, z_rr)`` (the first measurement) and ``log[n] = (c, z_src, z_rr)``."""
    ss = np.random.SeedSequence(seed).spawn(2)
    world = World(cfg, np.random.default_rng(ss[0]), np.random.default_rng(ss[1]))
    log = [(None, *world.measure())]
    truth = [world.robot_positions.copy()]
    for n in range(n_cycles):
        d = spread_directions(cfg.num_robots) if n < spread else world.source_position - world.robot_positions
        c = world.controls_from_directions(d)
        world.move(c)
        log.append((c, *world.measure()))
        truth.append(world.robot_positions.copy())
    return log, np.array(truth), world.source_position.copy()


def run(belief, log, truth, source):
    """Feed a log to a belief; per-cycle source error, mean robot error, final source estimate."""
    e_src, e_rob = [], []
    for n, (c, z_src, z_rr) in enumerate(log):
        if c is not None:
            belief.predict(c)
        belief.update(z_src, z_rr)
        e_src.append(np.linalg.norm(belief.source_estimate()[0] - source))
        e_rob.append(np.linalg.norm(belief.robot_estimate()[0] - truth[n], axis=1).mean())
    return np.array(e_src), np.array(e_rob), belief.source_estimate()[0]


def copy_particles(src, dst):
    """Give the reference ``dst`` the particles of the fast filter ``src`` (not its weights)."""
    dst.robot_particles = np.array(src.robot_particles)
    dst.source_particles = np.array(src.source_particles)


def snapshot(f):
    return dict(
        robots=np.array(f.robot_particles),
        sources=np.array(f.source_particles),
        lwr=np.array(f.log_robot_weights),
        lws=np.array(f.log_source_weights),
        health=f.health.as_dict(),
        rng=f.rng.bit_generator.state,
        src_est=f.source_estimate()[0],
        rob_est=f.robot_estimate()[0],
    )


def assert_same_state(a, b):
    for key in ("robots", "sources", "lwr", "lws", "src_est", "rob_est"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert a["health"] == b["health"]
    assert a["rng"] == b["rng"]


def assert_healthy(f):
    """Finite, normalised weights; finite particles and estimates."""
    wr, ws = f.robot_weights, f.source_weights
    assert np.all(np.isfinite(wr)) and np.all(np.isfinite(ws))
    assert np.all(np.isfinite(f.robot_particles)) and np.all(np.isfinite(f.source_particles))
    assert wr.sum() == pytest.approx(1.0, abs=1e-10)
    np.testing.assert_allclose(ws.sum(axis=-1), 1.0, atol=1e-10)
    for est in (f.source_estimate(), f.robot_estimate()):
        assert all(np.all(np.isfinite(a)) for a in est)


def warmed_up(cfg, seed=0, n_cycles=10, cls=RBPF):
    log, truth, src = simulate(cfg, seed, n_cycles)
    f = cls(cfg, seed + 1)
    run(f, log, truth, src)
    return f, truth[-1], src


# ================================================================ (a) reference: the yardstick itself
def test_reference_weights_match_brute_force():
    """The reference's weight step against a hand-written loop in linear scale (eq. 8-9)."""
    cfg = small_config(2, m_r=3, m_s=4)
    ref = ReferenceRBPF(cfg, 0)
    ref.predict(np.array([[0.0, 1.0], [1.0, 0.0]]))
    ref.log_source_weights = np.log(np.random.default_rng(1).dirichlet(np.ones(4), size=3))
    ref.log_robot_weights = np.log([0.2, 0.5, 0.3])
    prev_ws, prev_wr = ref.source_weights.copy(), ref.robot_weights.copy()
    z_src, z_rr = np.array([130.0, 135.0]), np.array([5.2])

    def pdf(z, r):
        var = max(r * 0.1, 0.01)
        return np.exp(-0.5 * (z - r) ** 2 / var) / np.sqrt(2 * np.pi * var)

    ws = np.zeros((3, 4))
    wr = np.zeros(3)
    for i in range(3):
        x = ref.robot_particles[i]
        p_rr = pdf(z_rr[0], np.linalg.norm(x[0] - x[1]))
        for j in range(4):
            s = ref.source_particles[i, j]
            p = pdf(z_src[0], np.linalg.norm(s - x[0])) * pdf(z_src[1], np.linalg.norm(s - x[1]))
            ws[i, j] = prev_ws[i, j] * p
        wr[i] = prev_wr[i] * p_rr * ws[i].sum()
        ws[i] /= ws[i].sum()
    wr /= wr.sum()
    ref.weight(z_src, z_rr)
    np.testing.assert_allclose(ref.source_weights, ws, rtol=1e-10)
    np.testing.assert_allclose(ref.robot_weights, wr, rtol=1e-10)


# ================================================================ (a) exact agreement
@pytest.mark.parametrize("k", [1, 2, 3])
def test_weights_equal_reference_without_resampling(k):
    """resample_threshold = 0: no resampling ever, weights accumulate over cycles; on the same
    particles the fast filter's normalised weights equal the reference's to ~1e-12."""
    cfg = small_config(k, m_r=40, m_s=25, resample_threshold=0.0)
    log, _, _ = simulate(cfg, seed=k, n_cycles=12)
    fast, ref = RBPF(cfg, 3), ReferenceRBPF(cfg, 4)
    for c, z_src, z_rr in log:
        if c is not None:
            fast.predict(c)
        copy_particles(fast, ref)
        fast.update(z_src, z_rr)
        ref.weight(z_src, z_rr)
        assert fast.health.robot_resamples == 0 and fast.health.source_resamples == 0
        assert fast.health.gated_ranges == 0
        assert np.max(np.abs(fast.robot_weights - ref.robot_weights)) < 1e-12
        assert np.max(np.abs(fast.source_weights - ref.source_weights)) < 1e-12
        np.testing.assert_allclose(fast.robot_weights, ref.robot_weights, rtol=1e-8, atol=1e-300)
        np.testing.assert_allclose(fast.source_estimate()[0], ref.source_estimate()[0], atol=1e-9)
        np.testing.assert_allclose(fast.robot_estimate()[0], ref.robot_estimate()[0], atol=1e-9)
        np.testing.assert_allclose(fast.source_estimate()[1], ref.source_estimate()[1], atol=1e-7)
        np.testing.assert_allclose(fast.robot_estimate()[1], ref.robot_estimate()[1], atol=1e-9)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_weight_step_equals_reference_in_paper_setting(k):
    """Paper setting (resampling every cycle): after a warm-up, the weight step (before
    resampling, ``RBPF._weight``) on the same particles equals the reference's."""
    cfg = small_config(k, m_r=50, m_s=40)
    log, _, _ = simulate(cfg, seed=10 + k, n_cycles=30)
    fast = RBPF(cfg, 5)
    for c, z_src, z_rr in log[:-1]:
        if c is not None:
            fast.predict(c)
        fast.update(z_src, z_rr)
    c, z_src, z_rr = log[-1]
    fast.predict(c)
    ref = ReferenceRBPF(cfg, 6)
    copy_particles(fast, ref)
    fast._weight(np.asarray(z_src, float), np.asarray(z_rr, float))
    ref.weight(z_src, z_rr)
    assert np.max(np.abs(fast.robot_weights - ref.robot_weights)) < 1e-12
    assert np.max(np.abs(fast.source_weights - ref.source_weights)) < 1e-12
    # the weights are not trivial: the check would catch a wrong likelihood
    assert effective_sample_size(ref.robot_weights) < 0.99 * cfg.num_robot_particles
    assert np.all(effective_sample_size(ref.source_weights) < 0.99 * cfg.num_source_particles)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_identical_trajectory_with_shared_random_stream(k):
    """Without source jitter (sigma_s2 = 0) the reference consumes the generator exactly as the
    fast filter does (prior, control errors, one uniform for the robot level, one per source
    row in order), so the same seed gives the same particles, cycle after cycle: this pins
    the whole predict/weight/resample pipeline, including that a resampled robot particle
    carries its own source set. (If the fast filter changes its order of random draws, this
    test has to follow; the statistical tests below do not depend on it.)"""
    cfg = small_config(k, m_r=40, m_s=30, sigma_s2=0.0)
    log, _, _ = simulate(cfg, seed=20 + k, n_cycles=40)
    fast, ref = RBPF(cfg, 99), ReferenceRBPF(cfg, 99)
    np.testing.assert_array_equal(fast.source_particles, ref.source_particles)
    for n, (c, z_src, z_rr) in enumerate(log):
        if c is not None:
            fast.predict(c)
            ref.predict(c)
        fast.update(z_src, z_rr)
        ref.update(z_src, z_rr)
        np.testing.assert_array_equal(fast.robot_particles, ref.robot_particles)
        np.testing.assert_array_equal(fast.source_particles, ref.source_particles)
        np.testing.assert_allclose(fast.source_estimate()[0], ref.source_estimate()[0], atol=1e-9)
        np.testing.assert_allclose(fast.robot_estimate()[0], ref.robot_estimate()[0], atol=1e-9)
        if n == 3:  # the comparison is not trivial: distinct robot hypotheses and source sets
            assert len({tuple(p) for p in fast.robot_particles.reshape(40, -1)}) > 10
            assert len({tuple(p) for p in fast.source_particles.reshape(-1, 2)}) > 10


# ================================================================ (a) statistical agreement
def paired_agreement(cfg, seeds, n_cycles):
    """Run both filters (independent seeds) on the same simulated logs; return per-seed
    mean source errors, mean robot errors and final source estimates of each."""
    out = {name: dict(src=[], rob=[], final=[]) for name in ("fast", "ref")}
    for s in seeds:
        log, truth, src = simulate(cfg, s, n_cycles)
        for name, f in (("fast", RBPF(cfg, 1000 + s)), ("ref", ReferenceRBPF(cfg, 2000 + s))):
            e_src, e_rob, final = run(f, log, truth, src)
            out[name]["src"].append(e_src.mean())
            out[name]["rob"].append(e_rob.mean())
            out[name]["final"].append(final)
    return {n: {k: np.array(v) for k, v in d.items()} for n, d in out.items()}


def assert_paired_close(a, b, slack):
    """Paired mean difference within sampling error: |mean| <= t_(1 - 1e-3/2, n-1) * SE + slack."""
    d = np.asarray(a) - np.asarray(b)
    n = d.shape[0]
    se = d.std(axis=0, ddof=1) / np.sqrt(n)
    t_crit = stats.t.ppf(1 - 0.5e-3, n - 1)
    assert np.all(np.abs(d.mean(axis=0)) <= t_crit * se + slack), (d.mean(axis=0), se, t_crit)


@pytest.mark.parametrize(
    "cfg, n_seeds, n_cycles",
    [
        (SLASSConfig.paper(1), 30, 60),
        (small_config(2, 30, 30), 30, 60),
        pytest.param(SLASSConfig.paper(2), 14, 80, marks=pytest.mark.slow),
        (small_config(3, 40, 40), 12, 60),
    ],
    ids=["K1-paper-30x30", "K2-30x30", "K2-paper-100x100", "K3-40x40"],
)
def test_statistical_agreement_with_reference(cfg, n_seeds, n_cycles):
    r = paired_agreement(cfg, range(n_seeds), n_cycles)
    f, g = r["fast"], r["ref"]
    # mean source error over cycles, per seed, agrees within sampling error
    assert_paired_close(f["src"], g["src"], slack=0.5)
    # mean robot error
    assert_paired_close(f["rob"], g["rob"], slack=0.05)
    # final estimates close in mean (per coordinate)
    assert_paired_close(f["final"], g["final"], slack=0.5)


def test_estimate_distribution_on_fixed_data():
    """One logged episode, many filter seeds: the distribution of the fast filter's final
    source estimate matches the reference's (means by Welch t, spreads by ratio)."""
    cfg = small_config(2, 30, 30)
    log, truth, src = simulate(cfg, seed=123, n_cycles=40)
    n_runs = 50
    fin = {"fast": [], "ref": []}
    for s in range(n_runs):
        fin["fast"].append(run(RBPF(cfg, 5000 + s), log, truth, src)[2])
        fin["ref"].append(run(ReferenceRBPF(cfg, 7000 + s), log, truth, src)[2])
    a, b = np.array(fin["fast"]), np.array(fin["ref"])
    for axis in range(2):
        t = stats.ttest_ind(a[:, axis], b[:, axis], equal_var=False)
        assert t.pvalue > 1e-3, (axis, a[:, axis].mean(), b[:, axis].mean())
        ratio = a[:, axis].std(ddof=1) / b[:, axis].std(ddof=1)
        assert 0.5 < ratio < 2.0, ratio
    # and the pooled error medians agree
    ea, eb = np.linalg.norm(a - src, axis=1), np.linalg.norm(b - src, axis=1)
    assert stats.mannwhitneyu(ea, eb).pvalue > 1e-3


# ================================================================ (b) convergence, paper K = 2
def test_paper_k2_scripted_brings_source_error_to_a_few_metres():
    cfg = SLASSConfig.paper(2)
    finals, early = [], []
    for seed in range(12):
        log, truth, src = simulate(cfg, seed=300 + seed, n_cycles=170)
        e_src, e_rob, _ = run(RBPF(cfg, seed), log, truth, src)
        finals.append(e_src[-1])
        early.append(e_src[0])
        assert np.all(np.isfinite(e_src))
    finals = np.array(finals)
    assert np.mean(finals < 5.0) >= 0.75, finals.round(2)
    assert np.median(finals) < 4.0, finals.round(2)
    assert np.median(early) > 10.0  # it really started from the uniform prior


# ================================================================ (c) input validation
BAD_SOURCE = [
    [np.nan, 100.0],
    [np.inf, 100.0],
    [100.0, -np.inf],
    [100.0],
    [100.0, 100.0, 100.0],
    [[100.0, 100.0]],
    "ab",
    None,
    ["a", "b"],
    np.array([1, 2], dtype=object),
    [True, False],
]
BAD_ROBOT = [[np.nan], [np.inf], [-np.inf], [], [5.0, 5.0], [[5.0]], None, "x"]
BAD_CONTROLS = [
    [[np.nan, 0.0], [1.0, 0.0]],
    [[np.inf, 0.0], [1.0, 0.0]],
    [1.0, 0.0, 1.0, 0.0],
    [1.0, 0.0],
    [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
    [[1.0, 0.0]] * 3,
    None,
    "up",
    [["a", "b"], ["c", "d"]],
]


@pytest.mark.parametrize("cls", FILTERS)
@pytest.mark.parametrize("bad", BAD_SOURCE, ids=repr)
def test_bad_source_ranges_rejected_state_unchanged(cls, bad):
    f, _, _ = warmed_up(small_config(2, 20, 20), cls=cls)
    before = snapshot(f)
    with pytest.raises(ValueError, match="source_ranges"):
        f.update(bad, [5.0])
    assert_same_state(before, snapshot(f))


@pytest.mark.parametrize("cls", FILTERS)
@pytest.mark.parametrize("bad", BAD_ROBOT, ids=repr)
def test_bad_robot_ranges_rejected_state_unchanged(cls, bad):
    f, _, _ = warmed_up(small_config(2, 20, 20), cls=cls)
    before = snapshot(f)
    with pytest.raises(ValueError, match="robot_ranges"):
        f.update([120.0, 118.0], bad)
    assert_same_state(before, snapshot(f))


@pytest.mark.parametrize("cls", FILTERS)
@pytest.mark.parametrize("bad", BAD_CONTROLS, ids=repr)
def test_bad_controls_rejected_state_unchanged(cls, bad):
    f, _, _ = warmed_up(small_config(2, 20, 20), cls=cls)
    before = snapshot(f)
    with pytest.raises(ValueError, match="controls"):
        f.predict(bad)
    assert_same_state(before, snapshot(f))


@pytest.mark.parametrize("cls", FILTERS)
def test_constructor_validation(cls):
    with pytest.raises(ValueError, match="config"):
        cls({"num_robots": 2})
    with pytest.raises(ValueError, match="gate_sigma"):
        cls(small_config(), gate_sigma=0.0)


@pytest.mark.parametrize("cls", FILTERS)
def test_negative_ranges_accepted(cls):
    """A range slightly below 0 is a legitimate Gaussian sample near r = 0 (variance floor)."""
    f, _, _ = warmed_up(small_config(2, 20, 20), cls=cls)
    f.update([-0.05, 120.0], [-0.1])
    assert_healthy(f)
    f.update(np.array([-0.2, -0.01]), np.array([4.0]))
    assert_healthy(f)


@pytest.mark.parametrize("cls", FILTERS)
def test_robot_ranges_may_be_omitted_for_one_robot(cls):
    cfg = small_config(1, 20, 20)
    f = cls(cfg, 0)
    f.update([140.0])
    f.update(np.array([139.0]), None)
    f.update([138.5], [])
    f.update([138.0], np.zeros(0))
    f.predict([[0.7, 0.7]])
    f.update([137.0])
    assert_healthy(f)
    before = snapshot(f)
    with pytest.raises(ValueError, match="robot_ranges"):
        f.update([137.0], [1.0])
    assert_same_state(before, snapshot(f))


@pytest.mark.parametrize("cls", FILTERS)
def test_robot_ranges_required_for_two_robots(cls):
    f = cls(small_config(2, 10, 10), 0)
    with pytest.raises(ValueError, match="robot_ranges"):
        f.update([140.0, 138.0])


def test_integer_inputs_accepted():
    f = RBPF(small_config(2, 10, 10), 0)
    f.predict(np.array([[1, 0], [0, 1]]))
    f.update(np.array([140, 138]), np.array([5]))
    assert_healthy(f)


# ================================================================ (d) numerical faults
@pytest.mark.parametrize("cls", FILTERS)
def test_outlier_source_range_is_gated(cls):
    f, truth, src = warmed_up(small_config(2, 40, 40), n_cycles=15, cls=cls)
    est_before = f.source_estimate()[0]
    good = np.linalg.norm(truth - src, axis=1)
    f.update([1e4, good[1]], [np.linalg.norm(truth[0] - truth[1])])
    assert f.health.gated_ranges == 1
    assert f.health.last_gated == ["source[0]"]
    assert f.health.weight_resets == 0
    assert_healthy(f)
    assert np.linalg.norm(f.source_estimate()[0] - est_before) < 15.0  # not collapsed onto a far corner
    f.update(good, [np.linalg.norm(truth[0] - truth[1])])
    assert f.health.last_gated == [] and f.health.gated_ranges == 1
    assert f.health.as_dict()["gated_ranges"] == 1


@pytest.mark.parametrize("cls", FILTERS)
def test_outlier_robot_range_is_gated(cls):
    f, truth, src = warmed_up(small_config(3, 30, 20), n_cycles=10, cls=cls)
    good_src = np.linalg.norm(truth - src, axis=1)
    k1, k2 = pair_indices(3)
    good_rr = np.linalg.norm(truth[k1] - truth[k2], axis=1)
    bad_rr = good_rr.copy()
    bad_rr[2] = 1e4
    f.update(good_src, bad_rr)
    assert f.health.last_gated == ["robot[2]"] and f.health.gated_ranges == 1
    assert_healthy(f)
    # every range an outlier: nothing is used, the weights stay as they were
    f.update(np.full(3, 1e4), np.full(3, -1e4))
    assert f.health.gated_ranges == 7
    assert sorted(f.health.last_gated) == sorted([f"source[{k}]" for k in range(3)] + [f"robot[{k}]" for k in range(3)])
    assert_healthy(f)


def test_all_ranges_gated_leaves_weights_unchanged():
    cfg = small_config(2, 30, 30, resample_threshold=0.0)
    f, _, _ = warmed_up(cfg, n_cycles=8)
    wr, ws = f.robot_weights.copy(), f.source_weights.copy()
    f.update([1e4, 1e4], [1e4])
    assert f.health.gated_ranges == 3
    np.testing.assert_allclose(f.robot_weights, wr, atol=1e-13)
    np.testing.assert_allclose(f.source_weights, ws, atol=1e-13)


@pytest.mark.parametrize("cls", FILTERS)
def test_robot_on_the_source_zero_range(cls):
    """A robot exactly on the source: r ~ 0 for every particle, z = 0 (and slightly negative).
    The variance floor keeps every likelihood finite."""
    cfg = SLASSConfig(
        num_robots=1,
        robot_starts=((10.0, 0.0),),
        source_position=(0.0, 0.0),
        area=(0.0, 0.0, 1e-9, 1e-9),
        sigma_c2=0.0,
        sigma_s2=0.0,
        num_robot_particles=10,
        num_source_particles=10,
    )
    f = cls(cfg, 0)
    for _ in range(10):
        f.predict([[-1.0, 0.0]])
    np.testing.assert_array_equal(f.robot_particles, np.zeros((10, 1, 2)))  # on the source, exactly
    for z in (0.0, -0.05, 0.03, 0.0):
        f.update([z])
        assert_healthy(f)
    assert f.health.gated_ranges == 0 and f.health.weight_resets == 0
    assert np.linalg.norm(f.source_estimate()[0]) < 1e-8


def test_zero_range_weights_equal_reference():
    cfg = SLASSConfig(
        num_robots=2,
        robot_starts=((10.0, 0.0), (0.0, 10.0)),
        source_position=(5.0, 5.0),
        area=(0.0, 0.0, 10.0, 10.0),
        stop_radius=1.0,
        resample_threshold=0.0,
        num_robot_particles=20,
        num_source_particles=50,
    )
    fast, ref = RBPF(cfg, 0), ReferenceRBPF(cfg, 1)
    fast.predict([[-5.0, 5.0], [5.0, -5.0]])  # both robots (nearly) on the source, 0 m apart
    copy_particles(fast, ref)
    fast.update([0.0, 0.0], [0.0])
    ref.weight([0.0, 0.0], [0.0])
    assert_healthy(fast)
    assert np.max(np.abs(fast.robot_weights - ref.robot_weights)) < 1e-12
    assert np.max(np.abs(fast.source_weights - ref.source_weights)) < 1e-12


def test_all_robot_likelihoods_underflow_at_once():
    """A pair range of ~240 m while every robot particle has its pair ~5 m apart: plausible
    under the gate (the area allows it) but e^(-5e4) for every particle, 0 in linear scale.
    The log-domain weights still give the exact posterior; nothing is gated or reset."""
    cfg = small_config(2, 40, 30, resample_threshold=0.0)
    f, truth, src = warmed_up(cfg, n_cycles=5)
    ref = ReferenceRBPF(cfg, 0)
    copy_particles(f, ref)
    ref.log_robot_weights = f.log_robot_weights.copy()
    ref.log_source_weights = f.log_source_weights.copy()
    z_src = np.linalg.norm(truth - src, axis=1)
    rp = f.robot_particles
    z_rr = [np.max(np.linalg.norm(rp[:, 0] - rp[:, 1], axis=1)) + cfg.area_diagonal + 20.0]
    _, ll_rr = ref.log_likelihoods(z_src, z_rr)
    assert np.exp(ll_rr).max() == 0.0  # the premise: every particle underflows in linear scale
    f.update(z_src, z_rr)
    ref.weight(z_src, z_rr)
    assert f.health.gated_ranges == 0 and f.health.weight_resets == 0
    assert_healthy(f)
    assert np.max(np.abs(f.robot_weights - ref.robot_weights)) < 1e-9
    assert np.max(np.abs(f.source_weights - ref.source_weights)) < 1e-9


def test_all_source_likelihoods_underflow_at_once():
    """K = 3, converged source particles, each source range near the farthest plausible
    distance: the summed log-likelihood is below -745 for every source particle, so every
    weight is 0 in linear scale. The weight step (``RBPF._weight``, before resampling)
    still equals the log-domain reference; nothing is gated or reset."""
    cfg = small_config(3, 30, 30)
    log, truth, src = simulate(cfg, seed=4, n_cycles=60)
    f = RBPF(cfg, 2)
    run(f, log, truth, src)  # paper setting: weights uniform after the last resampling
    x0, y0, x1, y1 = cfg.area
    rp = f.robot_particles
    far = np.hypot(
        np.maximum(np.abs(rp[..., 0] - x0), np.abs(rp[..., 0] - x1)),
        np.maximum(np.abs(rp[..., 1] - y0), np.abs(rp[..., 1] - y1)),
    ).max(axis=0)
    z_src = far + 4.0 * np.sqrt(far * cfg.sigma_z2)  # 4 sigma beyond the farthest corner: kept by the gate
    k1, k2 = pair_indices(3)
    z_rr = np.linalg.norm(truth[-1][k1] - truth[-1][k2], axis=1)
    ref = ReferenceRBPF(cfg, 0)
    copy_particles(f, ref)
    ll_src, _ = ref.log_likelihoods(z_src, z_rr)
    assert np.exp(ll_src).max() == 0.0, ll_src.max()  # the premise
    f._weight(z_src, z_rr)
    ref.weight(z_src, z_rr)
    assert f.health.gated_ranges == 0 and f.health.weight_resets == 0
    assert_healthy(f)
    assert np.max(np.abs(f.source_weights - ref.source_weights)) < 1e-9
    assert np.max(np.abs(f.robot_weights - ref.robot_weights)) < 1e-9
    f.update(z_src, z_rr)  # and the full update (weight + resample) again on such ranges
    assert f.health.gated_ranges == 0 and f.health.weight_resets == 0
    assert_healthy(f)


@pytest.mark.parametrize("cls, module", [(RBPF, rbpf_module), (TwoStageFilter, two_stage_module)])
def test_non_finite_likelihood_resets_and_is_recorded(cls, module, monkeypatch):
    """Fault injection: a likelihood pass that returns NaN for every particle. The update of
    the level is skipped, the weights stay finite and normalised, ``weight_resets`` counts it."""
    cfg = small_config(2, 20, 20, resample_threshold=0.0)
    f, truth, src = warmed_up(cfg, n_cycles=5, cls=cls)
    wr, ws = f.robot_weights.copy(), f.source_weights.copy()

    def nan_pairs(z, robot_particles, pairs, keep, model, robust=None):
        return np.full(robot_particles.shape[0], np.nan)

    def nan_accumulate(acc, *args):
        acc[...] = np.nan

    monkeypatch.setattr(module, "pair_log_likelihood", nan_pairs)
    monkeypatch.setattr(module, "accumulate_range_loglik", nan_accumulate)
    f.update(np.linalg.norm(truth - src, axis=1), [np.linalg.norm(truth[0] - truth[1])])
    assert f.health.weight_resets >= 1
    assert f.health.as_dict()["weight_resets"] == f.health.weight_resets
    assert_healthy(f)
    np.testing.assert_allclose(f.robot_weights, wr, atol=1e-12)
    np.testing.assert_allclose(f.source_weights, ws, atol=1e-12)


def test_partially_non_finite_rows_get_zero_weight(monkeypatch):
    """NaN likelihoods for some robot particles only: those particles get zero weight, the
    others are weighted normally."""
    cfg = small_config(2, 20, 10, resample_threshold=0.0)
    f, truth, src = warmed_up(cfg, n_cycles=3)
    real = rbpf_module.accumulate_range_loglik

    def some_nan(acc, *args):  # the source pass, (M_r, M_s)
        real(acc, *args)
        acc[:5] = np.nan

    monkeypatch.setattr(rbpf_module, "accumulate_range_loglik", some_nan)
    f.update(np.linalg.norm(truth - src, axis=1), [np.linalg.norm(truth[0] - truth[1])])
    assert_healthy(f)
    np.testing.assert_array_equal(f.robot_weights[:5], 0.0)
    assert f.robot_weights[5:].sum() == pytest.approx(1.0)


# ================================================================ (e) weights, ESS, resampling
@pytest.mark.parametrize("thr", [1.0, 0.5, 0.0])
def test_weights_normalised_and_ess_in_range(thr):
    cfg = small_config(2, 30, 20, resample_threshold=thr)
    log, truth, src = simulate(cfg, seed=8, n_cycles=20)
    f = RBPF(cfg, 0)
    for c, z_src, z_rr in log:
        if c is not None:
            f.predict(c)
        f.update(z_src, z_rr)
        assert f.robot_weights.sum() == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(f.source_weights.sum(axis=1), 1.0, atol=1e-12)
        assert 1.0 - 1e-9 <= f.robot_ess() <= 30 + 1e-9
        ess = f.source_ess()
        assert ess.shape == (30,) and np.all(ess >= 1.0 - 1e-9) and np.all(ess <= 20 + 1e-9)
        if thr == 1.0:
            assert f.robot_ess() == pytest.approx(30.0)
            np.testing.assert_allclose(ess, 20.0)


def test_resample_threshold_semantics_and_counts():
    log, _, _ = simulate(small_config(2, 30, 20), seed=9, n_cycles=15)
    counts = {}
    for thr in (0.0, 0.5, 1.0):
        f = RBPF(small_config(2, 30, 20, resample_threshold=thr), 0)
        for c, z_src, z_rr in log:
            if c is not None:
                f.predict(c)
            f.update(z_src, z_rr)
        counts[thr] = (f.health.robot_resamples, f.health.source_resamples)
    n = len(log)
    assert counts[0.0] == (0, 0)
    assert counts[1.0] == (n, n * 30)  # every cycle, both levels, every source row
    assert 0 < counts[0.5][0] <= n and 0 < counts[0.5][1] <= n * 30


@HYP
@given(hnp.arrays(np.float64, st.integers(1, 40), elements=st.floats(0.0, 1.0)))
def test_ess_between_one_and_m(w):
    if w.sum() <= 0:
        w = np.ones_like(w)
    w = w / w.sum()
    ess = effective_sample_size(w)
    assert 1.0 - 1e-9 <= ess <= w.size * (1 + 1e-9)


def _counts(idx, m):
    return np.bincount(idx, minlength=m)


@HYP
@given(hnp.arrays(np.float64, st.integers(1, 30), elements=st.floats(0.0, 1.0)), st.integers(0, 2**32 - 1))
def test_systematic_resample_count_bounds(w, seed):
    if w.sum() <= 0:
        w = np.ones_like(w)
    w = w / w.sum()
    m = w.size
    idx = systematic_resample(w, np.random.default_rng(seed))
    assert idx.shape == (m,) and idx.min() >= 0 and idx.max() < m
    assert np.all(np.diff(idx) >= 0)
    cnt = _counts(idx, m)
    assert np.all(cnt >= np.floor(m * w - 1e-9)) and np.all(cnt <= np.ceil(m * w + 1e-9))
    assert np.all(cnt[w == 0] == 0)


@HYP
@given(
    hnp.arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 20)), elements=st.floats(0.0, 1.0)),
    st.integers(0, 2**32 - 1),
)
def test_systematic_resample_rows_bounds_and_equals_1d(w, seed):
    w = np.where(w.sum(axis=1, keepdims=True) > 0, w, 1.0)
    w = w / w.sum(axis=1, keepdims=True)
    r, m = w.shape
    idx = systematic_resample_rows(w, np.random.default_rng(seed))
    assert idx.shape == (r, m) and idx.min() >= 0 and idx.max() < m
    rng = np.random.default_rng(seed)  # the same uniforms, one per row in order
    for i in range(r):
        cnt = _counts(idx[i], m)
        assert np.all(cnt >= np.floor(m * w[i] - 1e-9)) and np.all(cnt <= np.ceil(m * w[i] + 1e-9))
        assert np.all(cnt[w[i] == 0] == 0)
        np.testing.assert_array_equal(idx[i], systematic_resample(w[i], rng))


def test_systematic_resampling_unbiased():
    """E[count_j] = M w_j over many draws, for the 1-D and the row versions."""
    rng = np.random.default_rng(0)
    w = rng.dirichlet(np.ones(7) * 0.7)
    m, n_draws = 7, 4000
    c1 = np.zeros(m)
    for _ in range(n_draws):
        c1 += _counts(systematic_resample(w, rng), m)
    rows = systematic_resample_rows(np.tile(w, (n_draws, 1)), rng)
    c2 = np.bincount(rows.ravel(), minlength=m)
    se = 0.5 / np.sqrt(n_draws)  # a count takes two adjacent values: std <= 0.5
    np.testing.assert_array_less(np.abs(c1 / n_draws - m * w), 5 * se)
    np.testing.assert_array_less(np.abs(c2 / n_draws - m * w), 5 * se)


def test_systematic_resampling_degenerate_weights():
    w = np.zeros(5)
    w[3] = 1.0
    np.testing.assert_array_equal(systematic_resample(w, np.random.default_rng(0)), [3] * 5)
    np.testing.assert_array_equal(
        systematic_resample_rows(np.stack([w, np.roll(w, 1)]), np.random.default_rng(0)), [[3] * 5, [4] * 5]
    )
    # slightly unnormalised rows (round-off) still give exactly M indices in range
    w = np.full(6, 1 / 6 - 1e-15)
    assert systematic_resample(w, np.random.default_rng(1)).shape == (6,)
    assert systematic_resample_rows(w[None], np.random.default_rng(1)).max() <= 5


# ================================================================ RBPF basics: init, predict, views
def test_initialisation():
    cfg = small_config(3, 30, 40)
    f = RBPF(cfg, 0)
    assert f.robot_particles.shape == (30, 3, 2) and f.robot_weights.shape == (30,)
    assert f.source_particles.shape == (30, 40, 2) and f.source_weights.shape == (30, 40)
    np.testing.assert_array_equal(f.robot_particles, np.broadcast_to(cfg.starts_array, (30, 3, 2)))
    np.testing.assert_allclose(f.robot_weights, 1 / 30)
    np.testing.assert_allclose(f.source_weights, 1 / 40)
    s = f.source_particles.reshape(-1, 2)
    assert np.all(s >= 0.0) and np.all(s <= 150.0)
    for axis in range(2):
        assert stats.kstest(s[:, axis], stats.uniform(0, 150).cdf).pvalue > 1e-3
    mean, cov = f.robot_estimate()
    np.testing.assert_allclose(mean, cfg.starts_array)
    np.testing.assert_allclose(cov, 0.0, atol=1e-12)


def test_predict_statistics():
    cfg = small_config(2, 4000, 5)
    f = RBPF(cfg, 0)
    s0 = np.array(f.source_particles)
    c = np.array([[0.6, 0.8], [0.0, 0.0]])
    f.predict(c)
    disp = f.robot_particles - cfg.starts_array
    np.testing.assert_array_equal(disp[:, 1], 0.0)  # zero control: no move, no error
    n = disp.shape[0]
    assert np.all(np.abs(disp[:, 0].mean(axis=0) - c[0]) < 5 * np.sqrt(0.025 / n))
    assert np.all(np.abs(disp[:, 0].var(axis=0) - 0.025) < 5 * 0.025 * np.sqrt(2 / n))
    jit = (np.array(f.source_particles) - s0).reshape(-1, 2)
    assert np.all(np.abs(jit.mean(axis=0)) < 5 * np.sqrt(0.1 / jit.shape[0]))
    assert np.all(np.abs(jit.var(axis=0) - 0.1) < 5 * 0.1 * np.sqrt(2 / jit.shape[0]))
    g = RBPF(small_config(2, 10, 5, sigma_s2=0.0), 0)
    s0 = np.array(g.source_particles)
    g.predict(c)
    np.testing.assert_array_equal(g.source_particles, s0)


def test_views_read_only_and_estimates_are_copies():
    f, _, _ = warmed_up(small_config(2, 10, 10), n_cycles=2)
    for arr in (f.robot_particles, f.source_particles):
        with pytest.raises(ValueError):
            arr[0, 0, 0] = 1.0
    m, _ = f.source_estimate()
    m[:] = -1.0
    assert np.all(f.source_estimate()[0] != -1.0)
    rm, _ = f.robot_estimate()
    rm[:] = -1.0
    assert np.all(f.robot_estimate()[0] != -1.0)


@pytest.mark.parametrize("cls", FILTERS)
def test_estimates_are_weighted_means_of_current_particles(cls):
    """After every update the estimates are the weighted means of the particles the filter
    now holds (not of a state before resampling)."""
    cfg = small_config(2, 30, 20)
    log, truth, src = simulate(cfg, seed=5, n_cycles=15)
    f = cls(cfg, 0)
    for c, z_src, z_rr in log:
        if c is not None:
            f.predict(c)
        f.update(z_src, z_rr)
        rmean, rcov = f.robot_estimate()
        exp_rmean = np.einsum("i,ikd->kd", f.robot_weights, f.robot_particles)
        np.testing.assert_allclose(rmean, exp_rmean, atol=1e-9)
        d = f.robot_particles - exp_rmean
        np.testing.assert_allclose(rcov, np.einsum("i,ika,ikb->kab", f.robot_weights, d, d), atol=1e-9)
        smean, _ = f.source_estimate()
        if cls is RBPF:
            wj = f.robot_weights[:, None] * f.source_weights
        else:
            wj = f.source_weights
        np.testing.assert_allclose(smean, np.einsum("ij,ijd->d", wj, f.source_particles), atol=1e-9)


def test_source_hypotheses():
    f, _, _ = warmed_up(small_config(2, 15, 10), n_cycles=3)
    rp, rw, sp, sw = f.source_hypotheses()
    assert rp.shape == (15, 2, 2) and rw.shape == (15,) and sp.shape == (15, 10, 2) and sw.shape == (15, 10)
    np.testing.assert_array_equal(sp, f.source_particles)


def test_same_seed_reproducible():
    cfg = small_config(2, 20, 20)
    log, truth, src = simulate(cfg, seed=1, n_cycles=10)
    a, b = RBPF(cfg, 42), RBPF(cfg, 42)
    run(a, log, truth, src)
    run(b, log, truth, src)
    np.testing.assert_array_equal(a.source_particles, b.source_particles)
    np.testing.assert_array_equal(a.robot_particles, b.robot_particles)


# ================================================================ (f) two-stage filter
@pytest.mark.parametrize("k", [1, 2, 3])
def test_two_stage_shapes(k):
    cfg = small_config(k, 12, 7)
    f = TwoStageFilter(cfg, 0)
    np.testing.assert_array_equal(f.robot_particles, np.broadcast_to(cfg.starts_array, (12, k, 2)))
    assert f.robot_particles.shape == (12, k, 2) and f.robot_weights.shape == (12,)
    assert f.source_particles.shape == (1, 84, 2) and f.source_weights.shape == (1, 84)
    z_rr = np.full(k * (k - 1) // 2, 5.0)
    f.update(np.full(k, 140.0), z_rr if k > 1 else None)
    f.predict(np.ones((k, 2)) / np.sqrt(2))
    assert f.source_particles.shape == (1, 84, 2)
    m, c = f.source_estimate()
    assert m.shape == (2,) and c.shape == (2, 2)
    m, c = f.robot_estimate()
    assert m.shape == (k, 2) and c.shape == (k, 2, 2)
    rp, rw, sp, sw = f.source_hypotheses()
    assert rp.shape == (1, k, 2) and rw.tolist() == [1.0] and sp.shape == (1, 84, 2) and sw.shape == (1, 84)
    assert f.robot_ess() <= 12 and f.source_ess().shape == (1,)


def test_two_stage_robot_update_uses_only_pair_ranges():
    cfg = small_config(2, 40, 10, resample_threshold=0.0)
    log, truth, src = simulate(cfg, seed=2, n_cycles=8)
    a, b = TwoStageFilter(cfg, 7), TwoStageFilter(cfg, 7)
    rng = np.random.default_rng(0)
    for c, z_src, z_rr in log:
        if c is not None:
            a.predict(c)
            b.predict(c)
        prev = a.log_robot_weights.copy()
        rp = np.array(a.robot_particles)
        a.update(z_src, z_rr)
        b.update(z_src + rng.normal(0, 20, size=2), z_rr)  # different source ranges
        np.testing.assert_array_equal(a.robot_weights, b.robot_weights)
        np.testing.assert_array_equal(a.robot_particles, b.robot_particles)
        # stage 1 is the pair-range posterior: w_i ∝ w_prev,i N(z_rr; r_i, r_i sigma_z2)
        r = np.linalg.norm(rp[:, 0] - rp[:, 1], axis=1)
        lw = prev + RangeModel(0.0, 1.0, 0.1, 0.01).log_likelihood(z_rr[0], r)
        np.testing.assert_allclose(a.robot_weights, np.exp(lw - np.logaddexp.reduce(lw)), atol=1e-12)


def test_two_stage_single_robot_is_dead_reckoning():
    cfg = small_config(1, 30, 10)
    f = TwoStageFilter(cfg, 0)
    for z in (140.0, 100.0, 10.0):
        f.predict([[1.0, 0.0]])
        f.update([z])
        np.testing.assert_allclose(f.robot_weights, 1 / 30)
    d = f.robot_particles[:, 0] - np.array([3.0, 0.0])
    assert np.all(np.abs(d.mean(axis=0)) < 0.5)


def test_two_stage_source_weights_from_robot_estimate():
    """Stage 2: source weights ∝ prev * prod_k N(z_k; ||x0 - xhat_k||), xhat the stage-1 mean."""
    cfg = small_config(2, 25, 8, resample_threshold=0.0)
    f, truth, src = warmed_up(cfg, n_cycles=4, cls=TwoStageFilter)
    prev = f.log_source_weights[0].copy()
    z_src = np.linalg.norm(truth - src, axis=1) + 1.0
    z_rr = [np.linalg.norm(truth[0] - truth[1])]
    sp = np.array(f.source_particles[0])
    f.update(z_src, z_rr)
    xhat = np.einsum("i,ikd->kd", f.robot_weights, f.robot_particles)  # no resampling: still the stage-1 mean
    lw = prev.copy()
    for k in range(2):
        lw += RangeModel(0.0, 1.0, 0.1, 0.01).log_likelihood(z_src[k], np.linalg.norm(sp - xhat[k], axis=1))
    np.testing.assert_allclose(f.source_weights[0], np.exp(lw - np.logaddexp.reduce(lw)), atol=1e-12)


def test_two_stage_converges_in_easy_setting():
    """Nearly noiseless motion (robot positions well known) and K = 2: the source is found."""
    cfg = small_config(2, 30, 30, sigma_c2=1e-4)
    errs = []
    for seed in range(4):
        log, truth, src = simulate(cfg, seed=seed, n_cycles=120)
        e_src, e_rob, _ = run(TwoStageFilter(cfg, seed), log, truth, src)
        errs.append(e_src[-1])
        assert e_rob[-1] < 1.0
    assert np.median(errs) < 3.0, errs
    assert max(errs) < 6.0, errs


def test_two_stage_is_used_by_the_estimator_field():
    from slass_env.belief import make_belief

    assert isinstance(make_belief(small_config(2, belief="two_stage"), np.random.default_rng(0)), TwoStageFilter)
    assert isinstance(make_belief(small_config(2), np.random.default_rng(0)), RBPF)


# ================================================================ (g) memory
@pytest.mark.parametrize("cls", FILTERS)
def test_memory_k3_paper(cls):
    from slass_lab.benchmarks.bench_filter import memory_peak

    cfg = SLASSConfig.paper(3)
    log, truth, src = simulate(cfg, seed=0, n_cycles=3)
    peak = memory_peak(cls, cfg, log)
    assert peak < 100, f"peak {peak:.1f} MB"


@pytest.mark.parametrize("cls", FILTERS)
def test_weights_set_by_hand_must_be_normalised_log_weights_and_radius_a_distance(cls):
    """Weights that do not sum to one would bias every estimate silently: refused, state unchanged."""
    f, _, _ = warmed_up(small_config(2, 20, 20), cls=cls)
    m_r, sets = f.log_robot_weights.shape[0], f.log_source_weights.shape
    before = snapshot(f)
    for bad in (np.zeros(m_r), np.full(m_r, np.nan), np.full(m_r, np.inf), np.zeros(m_r + 1), ["a"] * m_r):
        with pytest.raises(ValueError, match="log_robot_weights"):
            f.log_robot_weights = bad
    with pytest.raises(ValueError, match="log_source_weights"):
        f.log_source_weights = np.zeros(sets)
    assert_same_state(before, snapshot(f))
    one = np.full(m_r, -np.inf)
    one[3] = 0.0  # all the weight on particle 3 (-inf: a zero weight)
    f.log_robot_weights = one
    np.testing.assert_array_equal(f.robot_estimate()[0], f.robot_particles[3])
    for radius in (-1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="radius"):
            f.stop_probability(radius)


@pytest.mark.parametrize("cls", FILTERS)
def test_the_generator_and_the_gate_are_checked_as_what_they_are(cls):
    cfg = small_config(2, 10, 10)
    for bad in (1.5, "a", True, -1):
        with pytest.raises(ValueError, match="rng"):
            cls(cfg, rng=bad)
    for bad in ("8", True, 0.0):
        with pytest.raises(ValueError, match="gate_sigma"):
            cls(cfg, rng=0, gate_sigma=bad)
    same = [cls(cfg, rng=r).source_particles for r in (np.int64(4), 4, np.random.SeedSequence(4))]
    np.testing.assert_array_equal(same[0], same[1])  # an int64 seed is the int's
    np.testing.assert_array_equal(same[1], same[2])  # default_rng(4) is default_rng(SeedSequence(4))
