"""The numba kernels of the MI objective (eq. 10) against their readable numpy references,
the sample design shared by the evaluations of a decision, and the quasi-Newton ascent."""

from __future__ import annotations

import numpy as np
import pytest
from test_mutual_information import MODEL, PAPER_COUNTS, make_belief

from policies.mi.ascent import heading_gradient, quasi_newton_ascent
from policies.mi.draws import common_draws
from policies.mi.kernel import _exp_inplace
from policies.mi.objective import (
    MutualInformationObjective,
    mutual_information,
    mutual_information_and_gradient,
)
from policies.mi.selection import (
    merge_sources,
    merge_sources_numba,
    outer_points,
    outer_points_numba,
    select_robots,
)
from slass_env.model import RangeModel

CASES = [
    (k, kind, layout, dup)
    for k in (1, 2, 3)
    for kind, layout, dup in [
        ("broad", "close", False),
        ("concentrated", "near", True),
        ("multimodal", "spread", False),
    ]
]


def _both(belief, **options):
    x, w, s, ws = belief
    numba = MutualInformationObjective(w, s, ws, **options)
    numpy = MutualInformationObjective(w, s, ws, backend="numpy", **options)
    return x, numba, numpy


@pytest.mark.parametrize("k,kind,layout,dup", CASES)
def test_numba_kernel_matches_the_numpy_reference(k, kind, layout, dup):
    belief = make_belief(kind, layout, k, *PAPER_COUNTS[k], seed=61 + k, duplicates=dup)
    x, numba, numpy = _both(belief, **MODEL)
    v1, g1 = numba.value_and_gradient(x)
    v0, g0 = numpy.value_and_gradient(x)
    assert v1 == pytest.approx(v0, rel=1e-12, abs=1e-13)
    np.testing.assert_allclose(g1, g0, rtol=1e-9, atol=1e-12 * np.max(np.abs(g0)))
    assert numba.value(x) == v1  # the value path is the same arithmetic, bit for bit


def test_numba_kernel_matches_on_extreme_inputs():
    x, w, s, ws = make_belief("broad", "close", 3, 20, 50, seed=41)
    ws[:, ::2] = 1e-300
    w[::3] = 1e-200
    for xx in (x, x + 1e5, np.broadcast_to(s[:, :1, :], x.shape).copy()):
        xx, numba, numpy = _both((xx, w, s, ws))
        v1, g1 = numba.value_and_gradient(xx)
        v0, g0 = numpy.value_and_gradient(xx)
        assert np.isfinite(v1) and np.all(np.isfinite(g1))
        assert v1 == pytest.approx(v0, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(g1, g0, rtol=1e-8, atol=1e-10 * max(1.0, np.max(np.abs(g0))))


def test_other_range_model_and_budget_match():
    belief = make_belief("multimodal", "near", 2, 40, 60, seed=67)
    options = dict(range_model=RangeModel(0.5, 1.2, 0.3, 0.05), n_robot=7, n_outer=10, n_draws=4, seed=3)
    x, numba, numpy = _both(belief, **options)
    v1, g1 = numba.value_and_gradient(x)
    v0, g0 = numpy.value_and_gradient(x)
    assert v1 == pytest.approx(v0, rel=1e-12)
    np.testing.assert_allclose(g1, g0, rtol=1e-9, atol=1e-12 * np.max(np.abs(g0)))


def test_exp_is_accurate_to_an_ulp_or_two():
    x = np.concatenate([np.linspace(-700.0, 600.0, 200_001), np.random.default_rng(0).uniform(-50, 5, 10_000)])
    e = x.copy()
    _exp_inplace(e, np.empty(x.size, dtype=np.int64), x.size)
    assert np.max(np.abs(e / np.exp(x) - 1.0)) < 5e-16
    low = np.array([-800.0, -1e300])  # below -700 the kernel clips to exp(-700)
    _exp_inplace(low, np.empty(2, dtype=np.int64), 2)
    assert np.all(low == low[0]) and low[0] == pytest.approx(np.exp(-700.0), rel=1e-15)


# --------------------------------------------------------------------------- the sample design


def _selection_cases():
    for k in (1, 2, 3):
        for kind in ("broad", "concentrated", "multimodal"):
            yield make_belief(kind, "close", k, *PAPER_COUNTS[k], seed=71 + k, duplicates=kind != "broad")
    x, w, s, ws = make_belief("broad", "close", 2, 10, 40, seed=19)
    ws[:, ::3] = 0.0  # zero-weight particles sort last and are dropped
    yield x, w, s, ws
    yield make_belief("broad", "close", 2, 10, 5, seed=19)  # fewer components than n_outer


@pytest.mark.parametrize("merge", [True, False])
def test_numba_merge_is_the_numpy_merge_bit_for_bit(merge):
    for _, w, s, ws in _selection_cases():
        idx, _, _ = select_robots(w, 24)
        ref = merge_sources(s[idx], ws[idx], merge)
        out = merge_sources_numba(s[idx], ws[idx], merge)
        for a, b in zip(ref, out):
            assert a.shape == b.shape and np.array_equal(a, b)


def _outer_points_loop(cw, counts, slots, n_outer, n_draws, k, seed):
    """The per-row loop that :func:`outer_points` vectorises (its readable form)."""
    from slass_env.belief.resampling import systematic_picks

    b = cw.shape[0]
    many = counts > n_outer
    p = n_outer * n_draws if np.any(many) else int(np.max(counts * (n_draws * (n_outer // counts))))
    pidx, pw, eps = np.zeros((b, p), dtype=np.intp), np.zeros((b, p)), np.zeros((b, p, k))
    for row in range(b):
        c = int(counts[row])
        table = common_draws(n_outer, n_draws, k, seed, int(slots[row]))
        if c > n_outer:
            pidx[row] = np.repeat(systematic_picks(cw[row], n_outer, normalise=True), n_draws)
            pw[row] = 1.0 / p
            eps[row] = table.reshape(-1, k)
        else:
            m = n_outer // c
            per = m * n_draws
            pidx[row, : c * per] = np.repeat(np.arange(c), per)
            pw[row, : c * per] = np.repeat(cw[row, :c] / per, per)
            eps[row, : c * per] = table[: m * c].reshape(m, c, n_draws, k).transpose(1, 0, 2, 3).reshape(c * per, k)
    return pidx, pw, eps


@pytest.mark.parametrize("n_outer,n_draws", [(48, 2), (8, 4), (100, 2)])
def test_outer_points_numpy_and_numba_are_the_per_row_loop(n_outer, n_draws):
    for x, w, s, ws in _selection_cases():
        idx, _, slots = select_robots(w, 24)
        _, cw, counts = merge_sources(s[idx], ws[idx], True)
        ref = _outer_points_loop(cw, counts, slots, n_outer, n_draws, x.shape[1], 0)
        for out in (
            outer_points(cw, counts, slots, n_outer, n_draws, x.shape[1], 0),
            outer_points_numba(cw, counts, slots, n_outer, n_draws, x.shape[1], 0),
        ):
            for a, b in zip(ref, out):
                assert a.shape == b.shape and np.array_equal(a, b)


def test_objective_reuses_its_design_and_equals_the_functions_bit_for_bit():
    x, w, s, ws = make_belief("multimodal", "near", 3, 300, 300, seed=73)
    objective = MutualInformationObjective(w, s, ws)
    v, g = mutual_information_and_gradient(x, w, s, ws)
    for shift in (0.0, 0.7, 0.0):  # other positions, then the first again
        xs = x + shift
        value, grad = objective.value_and_gradient(xs)
        assert value == mutual_information(xs, w, s, ws) and np.array_equal(
            grad, mutual_information_and_gradient(xs, w, s, ws)[1]
        )
    assert objective.value(x) == v and np.array_equal(objective.value_and_gradient(x)[1], g)
    assert objective.design(3) is objective.design(3)
    assert MutualInformationObjective(w, s, ws, check_values=False).value(x) == v  # the same, unchecked
    with pytest.raises(ValueError, match="robot_positions"):
        objective.value(x[:10])
    with pytest.raises(ValueError, match="backend"):
        MutualInformationObjective(w, s, ws, backend="fortran")


def test_numpy_reference_chunking_does_not_change_the_result():
    belief = make_belief("multimodal", "near", 3, 60, 80, seed=29)
    x, w, s, ws = belief
    v1, g1 = MutualInformationObjective(w, s, ws, backend="numpy").value_and_gradient(x)
    v2, g2 = MutualInformationObjective(w, s, ws, backend="numpy", chunk_elements=5000).value_and_gradient(x)
    assert v2 == pytest.approx(v1, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(g2, g1, rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------- the ascent over headings


def _quadratic(best, curvature, step=1.0):
    """I(theta) = -0.5 d^T H d with d the wrapped heading offsets, as (objective, project, counter)."""
    calls = []

    def objective(c):
        calls.append(1)
        d = np.angle(np.exp(1j * (np.arctan2(c[:, 1], c[:, 0]) - best)))
        grad_theta = -curvature @ d  # dI/dtheta, mapped back to dI/dc along the tangent
        tangent = np.stack([-c[:, 1], c[:, 0]], axis=1) / step**2
        return float(-0.5 * d @ curvature @ d), grad_theta[:, None] * tangent

    return objective, (lambda c: (c, True)), calls


def _start(objective, theta, step=1.0):
    c = step * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    value, g = objective(c)
    return c, value, g, True


def test_heading_gradient_is_the_derivative_along_the_circle():
    c = np.array([[0.6, 0.8], [-1.0, 0.0]])
    g = np.array([[1.0, 2.0], [0.5, -3.0]])
    np.testing.assert_allclose(heading_gradient(g, c), [0.6 * 2.0 - 0.8 * 1.0, 3.0])


def test_quasi_newton_reaches_the_best_headings_and_the_warm_start_saves_evaluations():
    best = np.array([0.4, -1.0, 2.0])
    curv = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 3.0]]) * 1e-4  # flat, like eq. (10)
    objective, project, calls = _quadratic(best, curv)
    moving = np.ones(3, dtype=bool)
    opts = dict(iterations=20, trust=0.5, angle_tolerance=1e-3)
    (c, value, feasible), b = quasi_newton_ascent(
        objective, project, _start(objective, best + 0.3), moving, 1.0, **opts
    )
    theta = np.arctan2(c[:, 1], c[:, 0])
    assert feasible and np.max(np.abs(theta - best)) < 5e-3 and value > -1e-9
    cold = len(calls)
    calls.clear()
    start = _start(objective, best - 0.05)
    (c, _, _), _ = quasi_newton_ascent(objective, project, start, moving, 1.0, curvature=b, **opts)
    assert np.max(np.abs(np.arctan2(c[:, 1], c[:, 0]) - best)) < 5e-3
    assert len(calls) < cold


def test_quasi_newton_keeps_stopped_robots_and_never_returns_a_worse_value():
    best = np.array([1.0, 0.0])
    objective, project, _ = _quadratic(best, np.eye(2) * 1e-4)
    moving = np.array([True, False])
    c0, v0, g0, _ = _start(objective, np.array([-1.5, 0.0]))
    c0[1] = 0.0
    (c, value, _), _ = quasi_newton_ascent(
        objective, project, (c0, v0, g0, True), moving, 1.0, iterations=6, trust=0.5, angle_tolerance=1e-3
    )
    assert np.all(c[1] == 0.0) and value >= v0
    # a tiny budget still returns the best controls evaluated, never a rejected step
    (c, value, _), _ = quasi_newton_ascent(
        objective, project, (c0, v0, g0, True), moving, 1.0, iterations=1, trust=3.0, angle_tolerance=1e-3
    )
    assert value >= v0


# --------------------------------------------------------------------------- the policy


def test_mi_policy_options_and_same_seed_same_episode():
    import policies
    import slass_env

    with pytest.raises(ValueError, match="angle_tolerance"):
        policies.make("mi", angle_tolerance=-1.0)
    assert policies.make("mi", angle_tolerance=0.02).describe()["angle_tolerance"] == 0.02
    config = slass_env.SLASSConfig(num_robots=2, max_cycles=25)
    a, b = (policies.run_episode(config, policies.make("mi"), seed=5) for _ in range(2))
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))
    assert np.array_equal(np.array(a.source_estimates), np.array(b.source_estimates))
    assert all(a.planned_feasible)


@pytest.mark.parametrize(
    "options, field",
    [
        ({"foo": 1}, "foo"),
        ({"n_draws": 3}, "n_draws"),
        ({"n_outer": 0}, "n_outer"),
        ({"n_robot": 2.5}, "n_robot"),
        ({"seed": True}, "seed"),
        ({"merge_duplicates": "yes"}, "merge_duplicates"),
    ],
)
def test_mi_monte_carlo_options_are_refused_at_construction(options, field):
    import policies

    for name in ("mi", "two-stage"):
        with pytest.raises(ValueError, match=field):
            policies.make(name, **options)


def test_merge_bounds_are_ndarray_min_and_max_nan_included():
    """The merge's bounding box (a plain loop, see ``_bounds``) is ``min`` / ``max`` of the
    points' coordinates, NaN wherever a coordinate is NaN, as numpy's reductions give."""
    from policies.mi.selection import _bounds

    rng = np.random.default_rng(4)
    for m in (1, 2, 7, 50):
        p = rng.normal(0.0, 30.0, (m, 2))
        for nan_at in (None, 0, m - 1):
            q = p.copy()
            if nan_at is not None:
                q[nan_at, nan_at % 2] = np.nan
            got = _bounds(q)
            ref = (q[:, 0].min(), q[:, 0].max(), q[:, 1].min(), q[:, 1].max())
            np.testing.assert_array_equal(np.array(got), np.array(ref))
