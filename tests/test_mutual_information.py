"""Tests of the information objective (eq. 10-11) in :mod:`policies.mi.objective`.

The accuracy tests compare the estimate with a brute-force Monte Carlo reference written
here (>= 1e5 samples, plain definition H(p_i) - sum_j w_ij H(z | j), eq. 10 with the range
model of eq. 1) on realistic beliefs at the paper's particle counts.
"""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from scipy.special import logsumexp

from policies.mi.objective import (
    DEFAULT_MC_OPTIONS,
    mutual_information,
    mutual_information_and_gradient,
)
from slass_env.model import RangeModel

MODEL = dict(range_model=RangeModel(alpha0=0.0, alpha=1.0, sigma_z2=0.1, variance_floor=0.01))
PAPER_COUNTS = {1: (30, 30), 2: (100, 100), 3: (300, 300)}
STARTS = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
LAYOUTS = {
    "close": STARTS + 1.0,  # the start formation
    "spread": np.array([[10.0, 20.0], [60.0, 5.0], [20.0, 70.0]]),
    "near": np.array([[95.0, 97.0], [104.0, 95.0], [99.0, 106.0]]),  # 5-7 m from the source
}
MODES = np.array([[100.0, 100.0], [60.0, 120.0], [120.0, 50.0]])


def make_belief(kind, layout, k, m_r, m_s, seed, duplicates=False, robot_std=1.0):
    """(robot_positions, robot_weights, source_particles, source_weights) of a realistic belief.

    ``kind``: "broad" (uniform on [0,150]^2), "concentrated" (blob of std 3 m at the
    source (100, 100)), "multimodal" (3 blobs of std 4 m). Robot particles are jittered
    copies of the layout. ``duplicates``: a resampled belief, robot particles copied with
    their whole source sets from m_r/5 ancestors and source particles from m_s/3.
    """
    rng = np.random.default_rng(seed)
    x = LAYOUTS[layout][None, :k] + robot_std * rng.standard_normal((m_r, k, 2))
    if kind == "broad":
        s = rng.uniform(0.0, 150.0, (m_r, m_s, 2))
    elif kind == "concentrated":
        s = MODES[0] + 3.0 * rng.standard_normal((m_r, m_s, 2))
    elif kind == "multimodal":
        s = MODES[rng.integers(0, 3, (m_r, m_s))] + 4.0 * rng.standard_normal((m_r, m_s, 2))
    else:
        raise ValueError(kind)
    w = rng.uniform(0.5, 1.5, m_r)
    ws = rng.uniform(0.5, 1.5, (m_r, m_s))
    if duplicates:
        anc = np.sort(rng.integers(0, max(1, m_r // 5), m_r))
        x, s, ws = x[anc], s[anc], ws[anc]
        w = np.ones(m_r)
        src_anc = np.sort(rng.integers(0, max(1, m_s // 3), (m_r, m_s)), axis=1)
        s = np.take_along_axis(s, src_anc[..., None], axis=1)
        ws = np.ones((m_r, m_s))
    return x, w, s, ws


def reference_mi(x, w, s, ws, n_samples=100_000, seed=12345, alpha0=0.0, alpha=1.0, sigma_z2=0.1, variance_floor=0.01):
    """Brute-force Monte Carlo of eq. (10): sum_i w_i [H(p_i) - sum_j w_ij H(z | j)].

    H(p_i) = -E log p_i(z) with z drawn from the mixture p_i (j ~ w_i., then z ~ N(mean_j,
    diag var_j), eq. 1); ceil(n_samples / M_r) samples per robot particle, so at least
    n_samples in all, and log p_i summed over every component. Returns (estimate,
    standard error).
    """
    rng = np.random.default_rng(seed)
    m_r, k, _ = x.shape
    m_s = s.shape[1]
    w = w / w.sum()
    wn = ws / ws.sum(axis=1, keepdims=True)
    per = math.ceil(n_samples / m_r)
    r = np.linalg.norm(x[:, None, :, :] - s[:, :, None, :], axis=-1)  # (M_r, M_s, K)
    mean = alpha0 + alpha * r
    var = np.maximum(r * sigma_z2, variance_floor)
    h_cond = np.sum(wn * 0.5 * np.sum(np.log(2 * np.pi * np.e * var), axis=2), axis=1)  # (M_r,)
    with np.errstate(divide="ignore"):
        log_norm = np.log(wn) - 0.5 * np.sum(np.log(2 * np.pi * var), axis=2)  # (M_r, M_s)
    h_mix = np.empty(m_r)
    se2 = np.empty(m_r)
    rows = max(1, 2_000_000 // (per * m_s))
    for start in range(0, m_r, rows):
        sl = slice(start, min(start + rows, m_r))
        b = sl.stop - sl.start
        # component j ~ w_i. by inverse CDF, then z ~ N(mean_j, diag var_j)
        cdf = np.cumsum(wn[sl], axis=1)
        cdf /= cdf[:, -1:]
        u = rng.random((b, per))
        j = np.stack([np.searchsorted(c, uu, side="right") for c, uu in zip(cdf, u)]).clip(0, m_s - 1)
        mj = np.take_along_axis(mean[sl], j[..., None], axis=1)
        vj = np.take_along_axis(var[sl], j[..., None], axis=1)
        z = mj + np.sqrt(vj) * rng.standard_normal((b, per, k))
        log_comp = np.broadcast_to(log_norm[sl][:, None, :], (b, per, m_s)).copy()
        for kk in range(k):
            d = z[:, :, None, kk] - mean[sl][:, None, :, kk]
            log_comp -= 0.5 * d * d / var[sl][:, None, :, kk]
        logp = logsumexp(log_comp, axis=2)  # (b, per)
        h_mix[sl] = -logp.mean(axis=1)
        se2[sl] = logp.var(axis=1) / per
    return float(np.dot(w, h_mix - h_cond)), float(math.sqrt(np.dot(w**2, se2)))


def tolerance(ref):
    return max(0.05, 0.05 * abs(ref))


# --------------------------------------------------------------------------- accuracy

ACCURACY_CASES = [
    (k, kind, layout, False)
    for k in (1, 2, 3)
    for kind in ("broad", "concentrated", "multimodal")
    for layout in ("close", "spread", "near")
] + [
    (k, kind, layout, True)
    for k, kind, layout in [
        (1, "broad", "close"),
        (1, "multimodal", "near"),
        (2, "concentrated", "close"),
        (2, "broad", "near"),
        (2, "multimodal", "spread"),
        (3, "broad", "close"),
        (3, "multimodal", "near"),
        (3, "concentrated", "spread"),
    ]
]


@pytest.mark.parametrize(
    "k,kind,layout,duplicates",
    ACCURACY_CASES,
    ids=[f"K{k}-{kind}-{layout}{'-dup' if d else ''}" for k, kind, layout, d in ACCURACY_CASES],
)
def test_accuracy_against_brute_force_monte_carlo(k, kind, layout, duplicates):
    m_r, m_s = PAPER_COUNTS[k]
    seed = (
        1000 * k
        + 100 * ["broad", "concentrated", "multimodal"].index(kind)
        + 10 * list(LAYOUTS).index(layout)
        + duplicates
    )
    belief = make_belief(kind, layout, k, m_r, m_s, seed, duplicates=duplicates)
    ref, se = reference_mi(*belief, seed=seed)
    assert se < 0.01  # the reference itself is precise enough for the comparison
    est = mutual_information(*belief, **MODEL)
    assert abs(est - ref) <= tolerance(ref), f"estimate {est:.4f} vs reference {ref:.4f} (se {se:.4f})"


def test_zeroth_order_would_not_pass_but_the_monte_carlo_scheme_does():
    """The regime where the zeroth-order Taylor form (log p at the component means) fails at K=3."""
    k, (m_r, m_s) = 3, (10, 300)
    x, w, s, ws = make_belief("broad", "close", k, m_r, m_s, seed=7)
    ref, _ = reference_mi(x, w, s, ws, seed=7)
    # zeroth-order Taylor: H ~ -sum_j w_j log p(mean_j)
    zeroth = 0.0
    wn = w / w.sum()
    for i in range(m_r):
        wi = ws[i] / ws[i].sum()
        r = np.linalg.norm(x[i][None] - s[i][:, None], axis=-1)
        mean, var = r, np.maximum(0.1 * r, 0.01)
        lc = -0.5 * np.sum(np.log(2 * np.pi * var)[None] + (mean[:, None] - mean[None]) ** 2 / var[None], axis=2)
        h0 = -np.sum(wi * logsumexp(lc + np.log(wi)[None], axis=1))
        zeroth += wn[i] * (h0 - np.sum(wi * 0.5 * np.sum(np.log(2 * np.pi * np.e * var), axis=1)))
    assert abs(zeroth - ref) > tolerance(ref)  # the naive form is out of tolerance here...
    assert abs(mutual_information(x, w, s, ws) - ref) <= tolerance(ref)  # ...the Monte Carlo scheme is not


def test_high_budget_converges_to_reference():
    belief = make_belief("multimodal", "close", 2, 100, 100, seed=3)
    ref, se = reference_mi(*belief, seed=3)
    est = mutual_information(*belief, n_robot=100, n_outer=100, n_draws=8)
    assert abs(est - ref) < 0.01 + 3 * se


# --------------------------------------------------------------------------- exact cases


def test_single_source_particle_gives_zero():
    x = np.array([[[0.0, 0.0], [5.0, 0.0]]])
    s = np.array([[[100.0, 100.0]]])
    value, grad = mutual_information_and_gradient(x, np.ones(1), s, np.ones((1, 1)))
    assert abs(value) < 1e-12
    assert np.all(np.abs(grad) < 1e-12)


def test_well_separated_sources_give_weight_entropy():
    # ranges 10, 60 and 120 m: the components are > 10 standard deviations apart
    x = np.zeros((1, 1, 2))
    s = np.array([[[10.0, 0.0], [0.0, 60.0], [120.0, 0.0]]])
    ws = np.array([[0.2, 0.3, 0.5]])
    value = mutual_information(x, np.ones(1), s, ws)
    assert value == pytest.approx(-np.sum(ws * np.log(ws)), abs=1e-9)


def test_identical_components_carry_no_information():
    # sources on a circle around a single robot: every range is the same
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    s = (30.0 * np.stack([np.cos(ang), np.sin(ang)], axis=-1))[None]
    value = mutual_information(np.zeros((1, 1, 2)), np.ones(1), s, np.ones((1, 12)))
    assert abs(value) < 1e-9


def test_more_information_near_a_concentrated_source():
    far = make_belief("concentrated", "close", 2, 100, 100, seed=5)
    near = make_belief("concentrated", "near", 2, 100, 100, seed=5)
    assert mutual_information(*near) > mutual_information(*far) + 1.0


# --------------------------------------------------------------------------- invariances, determinism


def test_deterministic_bit_for_bit():
    belief = make_belief("broad", "close", 3, 300, 300, seed=11)
    a = mutual_information(*belief)
    b, g1 = mutual_information_and_gradient(*belief)
    c, g2 = mutual_information_and_gradient(*belief)
    assert a == b == c
    assert np.array_equal(g1, g2)


def test_weight_scaling_and_source_order_do_not_matter():
    x, w, s, ws = make_belief("multimodal", "spread", 2, 100, 100, seed=13)
    base = mutual_information(x, w, s, ws)
    assert mutual_information(x, 7.0 * w, s, 3.0 * ws) == pytest.approx(base, rel=1e-12)
    perm = np.random.default_rng(0).permuted(np.tile(np.arange(100), (100, 1)), axis=1)
    s_p = np.take_along_axis(s, perm[..., None], axis=1)
    ws_p = np.take_along_axis(ws, perm, axis=1)
    assert mutual_information(x, w, s_p, ws_p) == pytest.approx(base, rel=1e-12)


def test_split_source_particle_is_the_same_belief():
    x, w, s, ws = make_belief("concentrated", "near", 2, 20, 50, seed=17)
    base = mutual_information(x, w, s, ws)
    # split every source particle into two exact copies of half the weight
    s2 = np.concatenate([s, s], axis=1)
    ws2 = np.concatenate([ws, ws], axis=1) / 2
    assert mutual_information(x, w, s2, ws2) == pytest.approx(base, rel=1e-12)


def test_zero_weight_robot_particle_is_ignored():
    x, w, s, ws = make_belief("broad", "close", 2, 10, 40, seed=19)
    w[3] = 0.0
    value, grad = mutual_information_and_gradient(x, w, s, ws)
    x2 = x.copy()
    x2[3] += 25.0
    ws2 = ws.copy()
    ws2[3] = 0.0  # its source weights may even be all zero
    assert mutual_information(x2, w, s, ws2) == value
    assert np.all(grad[3] == 0.0)


def test_duplicated_robot_particles_keep_accuracy():
    x, w, s, ws = make_belief("broad", "near", 2, 100, 100, seed=23)
    ref, _ = reference_mi(x, w, s, ws, seed=23)
    # every robot particle duplicated with its whole source set, the weight split
    x2, w2, s2, ws2 = np.repeat(x, 3, axis=0), np.repeat(w, 3) / 3, np.repeat(s, 3, axis=0), np.repeat(ws, 3, axis=0)
    assert abs(mutual_information(x2, w2, s2, ws2) - ref) <= tolerance(ref)


def test_chunking_does_not_change_the_result():
    belief = make_belief("multimodal", "near", 3, 60, 80, seed=29)
    v1, g1 = mutual_information_and_gradient(*belief)
    v2, g2 = mutual_information_and_gradient(*belief, chunk_elements=5000)
    assert v2 == pytest.approx(v1, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(g2, g1, rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------- gradient

GRADIENT_CASES = [
    ("multimodal", "spread", 1, 30, 30, False),
    ("concentrated", "near", 2, 100, 100, True),
    ("broad", "close", 3, 300, 300, False),
    ("concentrated", "near", 3, 40, 60, False),
]


@pytest.mark.parametrize("kind,layout,k,m_r,m_s,dup", GRADIENT_CASES)
def test_gradient_matches_central_differences(kind, layout, k, m_r, m_s, dup):
    x, w, s, ws = make_belief(kind, layout, k, m_r, m_s, seed=31, duplicates=dup)
    _, grad = mutual_information_and_gradient(x, w, s, ws)
    h = 1e-5
    scale = np.max(np.abs(grad))
    assert scale > 0
    rows = np.flatnonzero(np.abs(grad).sum(axis=(1, 2)) > 0)[:2]
    for i in rows:
        for kk in range(k):
            for d in range(2):
                xp, xm = x.copy(), x.copy()
                xp[i, kk, d] += h
                xm[i, kk, d] -= h
                fd = (mutual_information(xp, w, s, ws) - mutual_information(xm, w, s, ws)) / (2 * h)
                assert fd == pytest.approx(grad[i, kk, d], rel=1e-3, abs=1e-3 * scale)
    # the derivative the controller uses: the same control c_k added to every robot particle
    shift_grad = grad.sum(axis=0)
    for kk in range(k):
        for d in range(2):
            xp, xm = x.copy(), x.copy()
            xp[:, kk, d] += h
            xm[:, kk, d] -= h
            fd = (mutual_information(xp, w, s, ws) - mutual_information(xm, w, s, ws)) / (2 * h)
            assert fd == pytest.approx(shift_grad[kk, d], rel=1e-3, abs=1e-3 * np.max(np.abs(shift_grad)))


@pytest.mark.parametrize("kind,layout", [("broad", "close"), ("concentrated", "near"), ("multimodal", "close")])
def test_control_gradient_points_like_the_converged_one(kind, layout):
    belief = make_belief(kind, layout, 2, 100, 100, seed=37)
    _, g = mutual_information_and_gradient(*belief)
    _, g_ref = mutual_information_and_gradient(*belief, n_robot=100, n_outer=100, n_draws=8)
    a, b = g.sum(axis=0).ravel(), g_ref.sum(axis=0).ravel()
    assert a @ b / (np.linalg.norm(a) * np.linalg.norm(b)) > 0.9  # within ~25 degrees


def test_robot_on_a_source_particle_is_finite():
    x = np.array([[[50.0, 50.0], [60.0, 50.0]]])
    s = np.array([[[50.0, 50.0], [50.0, 50.05], [70.0, 70.0]]])  # r = 0 and r below the variance floor
    value, grad = mutual_information_and_gradient(x, np.ones(1), s, np.ones((1, 3)))
    assert np.isfinite(value) and np.all(np.isfinite(grad))


def test_extreme_inputs_are_finite():
    x, w, s, ws = make_belief("broad", "close", 3, 20, 50, seed=41)
    ws[:, ::2] = 1e-300  # tiny weights next to ordinary ones
    w[::3] = 1e-200
    for xx in (x, x + 1e5):  # ordinary and very far robots
        value, grad = mutual_information_and_gradient(xx, w, s, ws)
        assert np.isfinite(value) and np.all(np.isfinite(grad))
    xs = np.broadcast_to(s[:, :1, :], x.shape).copy()  # every robot on a source particle
    value, grad = mutual_information_and_gradient(xs, w, s, ws)
    assert np.isfinite(value) and np.all(np.isfinite(grad))


# --------------------------------------------------------------------------- validation


def _good():
    return make_belief("broad", "close", 2, 5, 7, seed=43)


@pytest.mark.parametrize(
    "index,bad,name",
    [
        (0, np.zeros((5, 2)), "robot_positions"),
        (0, np.zeros((5, 2, 3)), "robot_positions"),
        (1, np.ones(4), "robot_weights"),
        (2, np.zeros((4, 7, 2)), "source_particles"),
        (2, np.zeros((5, 7, 3)), "source_particles"),
        (3, np.ones((5, 6)), "source_weights"),
        (1, np.zeros(5), "robot_weights"),
        (1, -np.ones(5), "robot_weights"),
        (3, np.zeros((5, 7)), "source_weights"),
        (3, -np.ones((5, 7)), "source_weights"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_argument(index, bad, name):
    args = list(_good())
    args[index] = bad
    with pytest.raises(ValueError, match=name):
        mutual_information(*args)
    with pytest.raises(ValueError, match=name):
        mutual_information_and_gradient(*args)


@pytest.mark.parametrize(
    "index,name", [(0, "robot_positions"), (1, "robot_weights"), (2, "source_particles"), (3, "source_weights")]
)
def test_non_finite_inputs_raise(index, name):
    args = [a.copy() for a in _good()]
    args[index].flat[0] = np.nan
    with pytest.raises(ValueError, match=name):
        mutual_information(*args)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="n_samples"):
        mutual_information(*_good(), n_samples=3)
    with pytest.raises(ValueError, match="n_draws"):
        mutual_information(*_good(), n_draws=3)
    assert set(DEFAULT_MC_OPTIONS) >= {"n_robot", "n_outer", "n_draws", "seed"}


def test_range_model_is_one_value_object():
    belief = _good()
    model = RangeModel(alpha0=0.5, alpha=1.2, sigma_z2=0.3, variance_floor=0.05)
    value = mutual_information(*belief, range_model=model)
    assert value != mutual_information(*belief)  # the default is the paper's model
    assert value == mutual_information(*belief, range_model=RangeModel(0.5, 1.2, 0.3, 0.05))
    with pytest.raises(TypeError, match="range_model"):
        mutual_information(*belief, range_model=(0.5, 1.2, 0.3, 0.05))
    for loose in ("sigma2", "sigma_z2", "alpha0", "variance_floor"):  # the old loose scalars are rejected
        with pytest.raises(ValueError, match=loose):
            mutual_information(*belief, **{loose: 0.1})
    # its numbers are checked where it is built
    with pytest.raises(ValueError, match="variance_floor"):
        RangeModel(variance_floor=0.0)
    with pytest.raises(ValueError, match="sigma_z2"):
        RangeModel(sigma_z2=0.0)
    with pytest.raises(ValueError, match="alpha0"):
        RangeModel(alpha0=np.nan)


# --------------------------------------------------------------------------- cost


def test_memory_at_k3_paper_counts():
    """The paper's K = 3 counts (300 x 300) stay within 50 MB of Python allocations; the time of
    an evaluation is a benchmark figure (``slass_lab/benchmarks/bench_mi.py``), not a test."""
    belief = make_belief("broad", "close", 3, 300, 300, seed=47)
    value, grad = mutual_information_and_gradient(*belief)
    assert np.isfinite(value) and np.all(np.isfinite(grad))
    tracemalloc.start()
    try:
        mutual_information_and_gradient(*belief)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6


def test_memory_is_bounded_with_many_source_particles():
    # the pairwise terms would be 300 x 1000 x 1000 x 3 doubles (7 GB) if materialised
    belief = make_belief("broad", "spread", 3, 300, 1000, seed=53)
    tracemalloc.start()
    try:
        value, grad = mutual_information_and_gradient(*belief)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert np.isfinite(value) and np.all(np.isfinite(grad)) and peak < 100e6
