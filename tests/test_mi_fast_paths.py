"""The fast paths of the MI controller give the results of the plain ones, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from policies.mi.objective import MutualInformationObjective, mutual_information_and_gradient
from slass_env.model import RangeModel

MODEL = RangeModel(alpha0=0.0, alpha=1.0, sigma_z2=0.1, variance_floor=0.01)


def _belief(k, m_r, m_s, seed, zeros=True):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 30.0, (m_r, k, 2))
    w = rng.uniform(0.5, 1.5, m_r)
    s = rng.uniform(0.0, 150.0, (m_r, m_s, 2))
    s[:, 1::3] = s[:, ::3][:, : s[:, 1::3].shape[1]]  # resampling duplicates
    ws = rng.uniform(0.5, 1.5, (m_r, m_s))
    if zeros:
        ws[rng.random((m_r, m_s)) < 0.2] = 0.0
    return x, w, s, ws


@pytest.mark.parametrize("k,m_r,m_s", [(1, 30, 30), (2, 100, 100), (3, 60, 300)])
def test_log_source_weights_give_the_same_bits(k, m_r, m_s):
    x, w, s, ws = _belief(k, m_r, m_s, seed=k)
    with np.errstate(divide="ignore"):
        log_ws = np.log(ws)
    value, grad = mutual_information_and_gradient(x, w, s, np.exp(log_ws), range_model=MODEL)
    for check in (True, False):
        obj = MutualInformationObjective(w, s, log_ws, range_model=MODEL, log_source_weights=True, check_values=check)
        v2, g2 = obj.value_and_gradient(x)
        assert v2 == value
        assert np.array_equal(g2, grad)


@pytest.mark.parametrize(
    "bad,match",
    [(np.nan, "source_weights"), (np.inf, "source_weights"), ("row", "all zero")],
)
def test_log_source_weights_are_checked(bad, match):
    x, w, s, ws = _belief(2, 5, 7, seed=3, zeros=False)
    log_ws = np.log(ws)
    if bad == "row":
        log_ws[2] = -np.inf
    else:
        log_ws[1, 3] = bad
    with pytest.raises(ValueError, match=match):
        MutualInformationObjective(w, s, log_ws, range_model=MODEL, log_source_weights=True)


def test_compiled_projection_is_the_numpy_reference():
    from policies.projection import project_controls

    rng = np.random.default_rng(0)
    infeasible = 0
    for _ in range(3000):
        k = int(rng.integers(1, 6))
        pos = rng.uniform(0.0, float(rng.choice([2.0, 5.0, 10.0, 30.0])), (k, 2))
        c = rng.normal(size=(k, 2))
        c *= 2.0 / np.linalg.norm(c, axis=1, keepdims=True)
        moving = rng.random(k) < 0.8
        d_min, margin = float(rng.choice([2.0, 4.0, 5.0])), float(rng.choice([0.0, 1.0]))
        ref, ok_ref = project_controls(pos, c, moving, d_min, 2.0, margin=margin, backend="numpy")
        out, ok = project_controls(pos, c, moving, d_min, 2.0, margin=margin)
        assert np.array_equal(out, ref) and ok == ok_ref
        infeasible += not ok
    assert infeasible > 100  # the no-feasible-heading branch is exercised too


@pytest.mark.parametrize("k,m_r,m_s", [(1, 30, 30), (3, 60, 300)])
def test_control_terms_are_value_and_gradient_at_moved_particles(k, m_r, m_s):
    x, w, s, ws = _belief(k, m_r, m_s, seed=10 + k)
    c = np.random.default_rng(k).normal(size=(k, 2))
    obj = MutualInformationObjective(w, s, ws, range_model=MODEL)
    value, grad = obj.value_and_gradient(x + c[None])
    v2, g2 = obj.control_terms(x, c)
    assert v2 == value == obj.control_terms(x, c, want_grad=False)[0]
    assert np.array_equal(g2, grad.sum(axis=0))


def test_compiled_robot_selection_is_select_robots():
    from policies.mi.selection import select_robots, select_robots_numba

    rng = np.random.default_rng(4)
    for m_r in (5, 24, 25, 30, 100, 300):
        for case in range(20):
            w = rng.uniform(0.0, 1.0, m_r) ** (1 + 5 * case % 7)
            w[rng.random(m_r) < 0.2] = 0.0
            if case % 5 == 0:
                w[:] = 0.0
                w[rng.integers(0, m_r, 3)] = 1.0  # a few heavy particles: several picks each
            if not w.sum() > 0:
                w[0] = 1.0
            for n in (1, 7, 24):
                for a, b in zip(select_robots(w, n), select_robots_numba(w, n)):
                    assert np.array_equal(a, b) and a.dtype.kind == b.dtype.kind


def test_toward_start_option():
    import policies
    import slass_env

    with pytest.raises(ValueError, match="toward_start"):
        policies.make("mi", toward_start="yes")
    assert policies.make("mi").describe()["toward_start"] is False
    config = slass_env.SLASSConfig(num_robots=2, max_cycles=15)
    a, b = (policies.run_episode(config, policies.make("mi", toward_start=True), seed=2) for _ in range(2))
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))
