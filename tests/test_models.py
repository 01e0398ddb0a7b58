"""The measurement and motion models (paper eq. 1-4) and the log-weight normaliser."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import stats

from slass_env.belief.likelihood import normalise_log
from slass_env.model import (
    RangeModel,
    distances,
    measure,
    motion_step,
    num_pairs,
    pair_indices,
    unit_controls,
)

PAPER = dict(alpha0=0.0, alpha=1.0, sigma_z2=0.1, variance_floor=0.01)
HYP = settings(max_examples=60, deadline=None)

coords = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


def points(shape):
    return hnp.arrays(np.float64, shape, elements=coords)


# ---------------------------------------------------------------- likelihood by hand
def test_log_likelihood_worked_by_hand():
    # z = 10.5, r = 10, alpha0 = 0, alpha = 1, sigma_z2 = 0.1:
    #   mean = 0 + 1 * 10 = 10, var = 10 * 0.1 = 1, residual = 0.5
    #   log N = -0.5 * log(2 pi) - 0.5 * 0.5**2 / 1 = -0.9189385332046727 - 0.125
    #         = -1.0439385332046727
    v = RangeModel(0.0, 1.0, 0.1, 0.01).log_likelihood(10.5, np.array(10.0))
    assert v == pytest.approx(-1.0439385332046727, abs=1e-14)


def test_log_likelihood_worked_by_hand_nonzero_offset():
    # z = 7, r = 4, alpha0 = 1, alpha = 2, sigma_z2 = 0.5:
    #   mean = 1 + 2 * 4 = 9, var = 4 * 0.5 = 2, residual = -2, residual^2 / var = 2
    #   log N = -0.5 * (log(2 pi) + log 2 + 2) = -0.5 * (1.8378770664 + 0.6931471806 + 2)
    #         = -2.2655121234846454
    v = RangeModel(1.0, 2.0, 0.5, 0.01).log_likelihood(7.0, np.array(4.0))
    assert v == pytest.approx(-2.2655121234846454, abs=1e-14)
    mean, var = RangeModel(1.0, 2.0, 0.5, 0.01).mean_variance(np.array(4.0))
    assert (mean, var) == (9.0, 2.0)


def test_variance_floor_at_zero_range():
    # r = 0: r * sigma_z2 = 0, floored to 0.01 (the default floor, variance of a 0.1 m range)
    #   z = 0:   log N = -0.5 * (log(2 pi) + log 0.01) = -0.5 * (1.8378770664 - 4.6051701860)
    #            = 1.3836465597893728  (a density above 1: finite, not singular)
    #   z = 0.1: one standard deviation off, 0.5 less: 0.8836465597893728
    r = np.array([0.0, 0.0])
    mean, var = RangeModel(**PAPER).mean_variance(r)
    np.testing.assert_array_equal(var, [0.01, 0.01])
    np.testing.assert_array_equal(mean, [0.0, 0.0])
    v = RangeModel(**PAPER).log_likelihood(np.array([0.0, 0.1]), r)
    np.testing.assert_allclose(v, [1.3836465597893728, 0.8836465597893728], atol=1e-13)
    # the floor only acts below r = floor / sigma_z2 = 0.1 m
    _, var = RangeModel(**PAPER).mean_variance(np.array([0.05, 0.1, 0.2, 10.0]))
    np.testing.assert_allclose(var, [0.01, 0.01, 0.02, 1.0])


def test_negative_range_is_evaluated_as_is():
    # z = -0.1 at r = 0 is a legitimate Gaussian sample: same density as z = +0.1
    a = RangeModel(**PAPER).log_likelihood(-0.1, np.array(0.0))
    b = RangeModel(**PAPER).log_likelihood(0.1, np.array(0.0))
    assert np.isfinite(a) and a == pytest.approx(b)


# ---------------------------------------------------------------- motion model
def test_motion_noise_second_moment_is_0_05():
    # ||n||^2 = sigma_c2 * chi2(2): mean 2 sigma_c2 = 0.05, std 2 sigma_c2 = 0.05 per draw,
    # so the mean of N = 1e5 draws has standard error 0.05 / sqrt(1e5) = 1.6e-4.
    n_draws, sigma_c2 = 100_000, 0.025
    rng = np.random.default_rng(0)
    x0 = np.zeros((n_draws, 1, 2))
    c = np.array([[1.0, 0.0]])
    noise = motion_step(x0, c, sigma_c2, rng)[:, 0, :] - c[0]
    sq = np.sum(noise**2, axis=1)
    se = 2 * sigma_c2 / math.sqrt(n_draws)
    assert abs(sq.mean() - 0.05) < 5 * se
    # per axis: zero mean, variance sigma_c2, uncorrelated
    assert np.all(np.abs(noise.mean(axis=0)) < 5 * math.sqrt(sigma_c2 / n_draws))
    var_se = sigma_c2 * math.sqrt(2.0 / n_draws)
    assert np.all(np.abs(noise.var(axis=0) - sigma_c2) < 5 * var_se)
    assert abs(np.corrcoef(noise.T)[0, 1]) < 5 / math.sqrt(n_draws)


def test_zero_control_means_no_noise():
    rng = np.random.default_rng(1)
    x0 = np.array([[[3.0, 4.0], [10.0, 10.0]]] * 1000)  # (1000, K=2, 2)
    c = np.array([[0.0, 0.0], [0.0, 1.0]])
    x1 = motion_step(x0, c, 0.025, rng)
    np.testing.assert_array_equal(x1[:, 0], x0[:, 0])  # stopped robot: exactly in place
    assert np.all(x1[:, 1] != x0[:, 1] + c[1])  # moving robot: control error applied
    np.testing.assert_allclose(x1[:, 1].mean(axis=0), [10.0, 11.0], atol=0.03)


def test_motion_step_does_not_modify_its_input():
    x0 = np.zeros((5, 2, 2))
    before = x0.copy()
    motion_step(x0, np.ones((2, 2)), 0.025, np.random.default_rng(0))
    np.testing.assert_array_equal(x0, before)


def test_unit_controls_normalisation():
    d = np.array([[3.0, 4.0], [0.0, 0.0], [1e-12, 0.0], [-2.0, 0.0], [0.0, 0.5]])
    c = unit_controls(d, 1.0)
    np.testing.assert_allclose(c, [[0.6, 0.8], [0, 0], [0, 0], [-1, 0], [0, 1]])
    c2 = unit_controls(d, 2.5)
    np.testing.assert_allclose(np.linalg.norm(c2, axis=1), [2.5, 0, 0, 2.5, 2.5])
    assert np.all(np.isfinite(c)) and np.all(np.isfinite(c2))


@HYP
@given(points((4, 2)), st.floats(0.1, 10.0))
def test_unit_controls_property(d, step):
    c = unit_controls(d, step)
    norm_d = np.linalg.norm(d, axis=1)
    norm_c = np.linalg.norm(c, axis=1)
    for k in range(4):
        if norm_d[k] > 1e-8:
            assert norm_c[k] == pytest.approx(step, rel=1e-12)
            # same direction
            assert np.dot(c[k], d[k]) == pytest.approx(step * norm_d[k], rel=1e-9)
        else:
            assert norm_c[k] == 0.0


# ---------------------------------------------------------------- pairs and measurements
def test_pair_order():
    k1, k2 = pair_indices(3)
    assert list(zip(k1.tolist(), k2.tolist())) == [(0, 1), (0, 2), (1, 2)]
    k1, k2 = pair_indices(4)
    assert list(zip(k1.tolist(), k2.tolist())) == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    assert pair_indices(1)[0].size == 0 and pair_indices(2)[0].tolist() == [0]
    assert [num_pairs(k) for k in range(1, 6)] == [0, 1, 3, 6, 10]


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_measure_shapes(k):
    robots = np.arange(2 * k, dtype=float).reshape(k, 2) * 7.0
    z_src, z_rr = measure(robots, np.array([100.0, 100.0]), RangeModel(**PAPER), np.random.default_rng(0))
    assert z_src.shape == (k,) and z_rr.shape == (k * (k - 1) // 2,)
    assert np.all(np.isfinite(z_src)) and np.all(np.isfinite(z_rr))


def test_measure_statistics_match_eq1():
    robots = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 40.0]])
    src = np.array([100.0, 100.0])
    r_src = np.linalg.norm(robots - src, axis=1)
    r_rr = np.array([30.0, 40.0, 50.0])  # pairs (0,1), (0,2), (1,2) in that order
    rng = np.random.default_rng(42)
    n = 20_000
    zs = np.empty((n, 3))
    zr = np.empty((n, 3))
    for t in range(n):
        zs[t], zr[t] = measure(robots, src, RangeModel(**PAPER), rng)
    for z, r in ((zs, r_src), (zr, r_rr)):
        var = 0.1 * r
        assert np.all(np.abs(z.mean(axis=0) - r) < 5 * np.sqrt(var / n))
        assert np.all(np.abs(z.var(axis=0) - var) < 5 * var * np.sqrt(2.0 / n))
    # independence of the ranges (eq. 2): correlations near 0
    corr = np.corrcoef(np.hstack([zs, zr]).T)
    assert np.all(np.abs(corr[np.triu_indices(6, 1)]) < 5 / np.sqrt(n))


def test_measure_draw_order_source_first():
    robots = np.array([[0.0, 0.0], [5.0, 0.0]])
    src = np.array([100.0, 100.0])
    z_src, z_rr = measure(robots, src, RangeModel(**PAPER), np.random.default_rng(7))
    rng = np.random.default_rng(7)
    exp_src = RangeModel(**PAPER).sample(np.linalg.norm(robots - src, axis=1), rng)
    exp_rr = RangeModel(**PAPER).sample(np.array([5.0]), rng)
    np.testing.assert_array_equal(z_src, exp_src)
    np.testing.assert_array_equal(z_rr, exp_rr)


def test_sample_ranges_at_zero_uses_floor():
    z = RangeModel(**PAPER).sample(np.zeros(50_000), np.random.default_rng(3))
    assert abs(z.std() - 0.1) < 0.002  # sqrt(0.01) = 0.1
    assert np.any(z < 0)  # negative samples occur and are legitimate


# ---------------------------------------------------------------- property tests
@HYP
@given(points((3, 2)), points((3, 2)))
def test_distances_symmetric_nonnegative(a, b):
    d_ab = distances(a, b)
    assert d_ab.shape == (3,)
    np.testing.assert_array_equal(d_ab, distances(b, a))
    assert np.all(d_ab >= 0)
    np.testing.assert_allclose(d_ab, np.linalg.norm(a - b, axis=-1), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(distances(a, a), np.zeros(3))


@HYP
@given(st.integers(1, 5), st.integers(1, 6), st.data())
def test_distances_broadcast_shapes(n, m, data):
    a = data.draw(points((n, 1, 2)))
    b = data.draw(points((1, m, 2)))
    d = distances(a, b)
    assert d.shape == (n, m)
    np.testing.assert_array_equal(d, distances(b, a))
    a0, b0 = a.copy(), b.copy()
    distances(a, b)
    np.testing.assert_array_equal(a, a0)  # works in place on its temporaries only
    np.testing.assert_array_equal(b, b0)


@HYP
@given(
    hnp.arrays(np.float64, 5, elements=st.floats(-1e3, 1e4)),
    hnp.arrays(np.float64, 5, elements=st.floats(0.0, 1e4)),
    st.floats(-10, 10),
    st.floats(0.1, 5),
    st.floats(1e-3, 5),
    st.floats(1e-4, 1.0),
)
def test_log_likelihood_finite_and_matches_scipy(z, r, a0, a, sz2, floor):
    ll = RangeModel(a0, a, sz2, floor).log_likelihood(z, r)
    assert ll.shape == (5,)
    assert np.all(np.isfinite(ll))
    mean, var = RangeModel(a0, a, sz2, floor).mean_variance(r)
    assert np.all(var >= floor)
    np.testing.assert_allclose(ll, stats.norm.logpdf(z, mean, np.sqrt(var)), rtol=1e-10, atol=1e-10)


@HYP
@given(st.integers(1, 4), st.data())
def test_measure_property_shapes(k, data):
    robots = data.draw(hnp.arrays(np.float64, (k, 2), elements=st.floats(-200, 200)))
    src = data.draw(hnp.arrays(np.float64, 2, elements=st.floats(-200, 200)))
    seed = data.draw(st.integers(0, 2**32 - 1))
    z_src, z_rr = measure(robots, src, RangeModel(**PAPER), np.random.default_rng(seed))
    assert z_src.shape == (k,) and z_rr.shape == (num_pairs(k),)
    assert np.all(np.isfinite(z_src)) and np.all(np.isfinite(z_rr))


@HYP
@given(
    hnp.arrays(np.float64, st.integers(1, 50), elements=st.floats(-1e3, 1e3)),
    st.floats(-1e6, 1e6),
)
def test_normalise_log_sums_to_one(logw, offset):
    out, lse = normalise_log(logw + offset)
    w = np.exp(out)
    assert np.all(np.isfinite(out)) and np.isfinite(lse)
    # subtracting a normaliser of size L costs a few ulp(L) in every log-weight
    tol = 1e-12 + 8 * np.spacing(np.max(np.abs(logw + offset)))
    assert w.sum() == pytest.approx(1.0, abs=tol)
    assert out.max() <= tol
    np.testing.assert_allclose(lse, stats_logsumexp(logw + offset), rtol=1e-12, atol=1e-9)


@HYP
@given(hnp.arrays(np.float64, (4, 7), elements=st.floats(-800, 800)), st.data())
def test_normalise_log_rows_with_minus_inf(logw, data):
    mask = data.draw(hnp.arrays(np.bool_, (4, 7)))
    mask[:, 0] = False  # every row keeps at least one finite entry
    logw = np.where(mask, -np.inf, logw)
    out, lse = normalise_log(logw, axis=1)
    assert lse.shape == (4,) and np.all(np.isfinite(lse))
    np.testing.assert_allclose(np.exp(out).sum(axis=1), 1.0, atol=1e-12)
    assert np.all(np.isneginf(out[mask]))


def test_normalise_log_all_minus_inf():
    out, lse = normalise_log(np.full(5, -np.inf))
    assert np.isneginf(lse)
    assert np.all(np.isneginf(out))
    out, lse = normalise_log(np.array([[0.0, 1.0], [-np.inf, -np.inf]]), axis=1)
    assert np.isfinite(lse[0]) and np.isneginf(lse[1])
    assert np.exp(out[0]).sum() == pytest.approx(1.0)


def stats_logsumexp(x):
    from scipy.special import logsumexp

    return logsumexp(x)
