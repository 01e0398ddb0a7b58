"""Each compiled kernel (slass_env.belief.kernels) against its readable numpy twin
(slass_env.belief.kernels_numpy), on random batches; the batched filter against N single
filters, and its random-number use against numpy's."""

from __future__ import annotations

import numpy as np
import pytest

from slass_env import RBPF, SLASSConfig, TwoStageFilter
from slass_env.belief import BatchedRBPF, BatchedTwoStage, kernels
from slass_env.belief import kernels_numpy as twins
from slass_env.belief.kernels_numpy import _Fixed
from slass_env.belief.likelihood import RobustLikelihood, accumulate_range_loglik
from slass_env.belief.resampling import systematic_resample, systematic_resample_rows
from slass_env.model import RangeModel
from slass_env.model.bitgen import Generators, stream
from slass_env.model.geometry import pair_indices

RTOL = 1e-12


def random_rows(rng, n_env=3, rows=4, cols=7, k=2):
    sx, sy = rng.uniform(0, 150, (2, n_env * rows, cols))
    rx, ry = rng.uniform(0, 20, (2, n_env * rows, k))
    z = rng.uniform(-1, 200, (n_env, k))
    keep = rng.random((n_env, k)) < 0.8
    return sx, sy, rx, ry, z, keep


@pytest.mark.parametrize("k", [1, 2, 3, 5])
@pytest.mark.parametrize("alpha0, alpha", [(0.0, 1.0), (0.5, 1.1)])
def test_source_loglik_equals_twin(k, alpha0, alpha):
    rng = np.random.default_rng(k)
    sx, sy, rx, ry, z, keep = random_rows(rng, k=k)
    a = rng.normal(size=sx.shape)
    b = a.copy()
    accumulate_range_loglik(a, sx, sy, rx, ry, z, keep, RangeModel(alpha0, alpha, 0.1, 0.01))
    twins.source_loglik(b, sx, sy, rx, ry, z, keep, 4, alpha0, alpha, 0.1, 0.01)
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=1e-12)
    # from zero, whatever the array held: the same as on a zeroed array
    c, d = np.full(sx.shape, np.nan), np.zeros(sx.shape)
    accumulate_range_loglik(c, sx, sy, rx, ry, z, keep, RangeModel(alpha0, alpha, 0.1, 0.01), None, True)
    accumulate_range_loglik(d, sx, sy, rx, ry, z, keep, RangeModel(alpha0, alpha, 0.1, 0.01))
    np.testing.assert_array_equal(c, d)
    twins.source_loglik(b, sx, sy, rx, ry, z, keep, 4, alpha0, alpha, 0.1, 0.01, True)
    np.testing.assert_allclose(c, b, rtol=RTOL, atol=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("eps, b", [(0.1, 30.0), (0.0, 30.0), (0.5, 2.0), (0.9, 500.0)])
def test_source_loglik_robust_equals_twin(k, eps, b):
    """The robust likelihood's kernel against its twin, residuals from far below the mean to
    hundreds of standard deviations above it (both tails, log erfc's series, erf across 0)."""
    rng = np.random.default_rng(10 * k)
    sx, sy, rx, ry, z, keep = random_rows(rng, k=k, cols=40)
    z[0, 0], z[-1, -1] = 1e4, -50.0
    a = rng.normal(size=sx.shape)
    b_ = a.copy()
    model = RangeModel(0.5, 1.1, 0.1, 0.01)
    accumulate_range_loglik(a, sx, sy, rx, ry, z, keep, model, RobustLikelihood(eps, b))
    twins.source_loglik_robust(b_, sx, sy, rx, ry, z, keep, 4, 0.5, 1.1, 0.1, 0.01, eps, b)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, b_, rtol=1e-11, atol=1e-11)
    c, d = np.full(sx.shape, np.nan), np.zeros(sx.shape)
    accumulate_range_loglik(c, sx, sy, rx, ry, z, keep, model, RobustLikelihood(eps, b), True)
    accumulate_range_loglik(d, sx, sy, rx, ry, z, keep, model, RobustLikelihood(eps, b))
    np.testing.assert_array_equal(c, d)
    twins.source_loglik_robust(b_, sx, sy, rx, ry, z, keep, 4, 0.5, 1.1, 0.1, 0.01, eps, b, True)
    np.testing.assert_allclose(c, b_, rtol=1e-11, atol=1e-11)


def test_source_loglik_falls_back_when_the_variances_product_overflows():
    """Variances of 1e140 each (robots 1e141 m away): their product overflows, the sum of their logs does not."""
    sx = np.zeros((1, 3))
    rx = np.full((1, 3), 1e141)
    z = np.full((1, 3), 1e141)
    keep = np.ones((1, 3), dtype=bool)
    a, b = np.zeros((1, 3)), np.zeros((1, 3))
    accumulate_range_loglik(a, sx, sx, rx, rx, z, keep, RangeModel())
    twins.source_loglik(b, sx, sx, rx, rx, z, keep, 1, 0.0, 1.0, 0.1, 0.01)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_normalise_rows_equals_twin_with_faulty_rows():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 9)) * 50
    b = rng.normal(size=(6, 9)) * 300
    a[1] = -np.inf  # a row explaining nothing
    b[2, 3] = np.nan  # a NaN likelihood
    a[3, 0] = np.inf
    b[4] = -1e6  # every weight underflows in linear scale
    out = [np.empty_like(a) for _ in range(4)]
    lse = kernels.normalise_rows(a, b, 0.5, out[0], out[1])
    lse_twin = twins.normalise_rows(a, b, 0.5, out[2], out[3])
    np.testing.assert_array_equal(np.isfinite(lse), [True, False, False, False, True, True])
    np.testing.assert_allclose(lse, lse_twin, rtol=RTOL)
    good = np.isfinite(lse)
    np.testing.assert_allclose(out[0][good], out[2][good], rtol=RTOL, atol=1e-9)
    np.testing.assert_allclose(out[1], out[3], rtol=1e-10, atol=1e-300)
    np.testing.assert_allclose(out[1][good].sum(axis=1), 1.0, atol=1e-12)


def test_systematic_rows_equals_the_numpy_resampling_exactly():
    """The compiled row resampling is systematic_resample_rows exactly (the same uniforms, one
    per row), and agrees with the searchsorted form systematic_resample on generic weights."""
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(11) * 0.3, size=40)
    w[0] = 0.0
    w[0, 4] = 1.0  # degenerate
    w[1] = 1 / 11 - 1e-15  # a hair short of 1 in all
    u = rng.random(40)
    u[2] = np.nextafter(1.0, 0.0)
    u[3] = 0.0
    out = np.empty(w.shape, dtype=np.intp)
    kernels.systematic_rows(w, u, out)
    twin = np.empty_like(out)
    twins.systematic_rows(w, u, twin)
    np.testing.assert_array_equal(out, twin)
    np.testing.assert_array_equal(out, systematic_resample_rows(w, _Fixed(u)))
    for r in range(4, 40):
        np.testing.assert_array_equal(out[r], systematic_resample(w[r], _Fixed(u[r])))


def test_rbpf_resample_equals_twin():
    rng = np.random.default_rng(2)
    n, m_r, m_s = 3, 5, 6
    w_s = rng.dirichlet(np.ones(m_s), size=(n, m_r))
    u_s = rng.random((n, m_r))
    do_s = rng.random((n, m_r)) < 0.7
    a = np.stack([np.sort(rng.integers(0, m_r, m_r)) for _ in range(n)]).astype(np.intp)
    old = rng.normal(size=(2, n, m_r, m_s))
    new, new_twin = np.empty_like(old), np.empty_like(old)
    robots = rng.normal(size=(n, m_r, 2, 2))
    new_robots, new_robots_twin = np.empty_like(robots), np.empty_like(robots)
    est = [np.empty((n, 2)), np.empty((n, 2, 2)), np.empty((n, 2)), np.empty((n, 2, 2))]
    w = 1.0 / (m_r * m_s)
    log_ws, log_ws_twin = np.zeros((n, m_r, m_s)), np.zeros((n, m_r, m_s))
    kernels.rbpf_resample(w_s, u_s, do_s, old, new, a, robots, new_robots, w, est[0], est[1], log_ws, -np.log(m_s))
    twins.rbpf_resample(w_s, u_s, do_s, old, new_twin, a, robots, new_robots_twin, w, est[2], est[3], log_ws_twin,
                        -np.log(m_s))  # fmt: skip
    np.testing.assert_array_equal(log_ws, log_ws_twin)
    np.testing.assert_array_equal(log_ws, -np.log(m_s))
    np.testing.assert_array_equal(new, new_twin)
    np.testing.assert_allclose(est[0], est[2], rtol=1e-12)
    np.testing.assert_allclose(est[1], est[3], rtol=1e-10)
    np.testing.assert_array_equal(new_robots, new_robots_twin)
    np.testing.assert_array_equal(new_robots[1, 2], robots[1, a[1, 2]])


def test_moments_equal_twins():
    rng = np.random.default_rng(3)
    n, r, s, k = 2, 4, 5, 3
    sx, sy = rng.normal(size=(2, n, r, s)) * 30
    log_wr = np.log(rng.dirichlet(np.ones(r), size=n))
    log_ws = np.log(rng.dirichlet(np.ones(s), size=(n, r)))
    log_ws[1, 2] = -np.log(s)  # a uniform row takes the shortcut
    got = [np.empty((n, 2)), np.empty((n, 2, 2)), np.empty((n, 2)), np.empty((n, 2, 2))]
    kernels.moments(sx, sy, log_wr, log_ws, got[0], got[1])
    twins.moments(sx, sy, log_wr, log_ws, got[2], got[3])
    np.testing.assert_allclose(got[0], got[2], rtol=1e-12)
    np.testing.assert_allclose(got[1], got[3], rtol=1e-10)
    pts = rng.normal(size=(n, r, k, 2))
    got = [np.empty((n, k, 2)), np.empty((n, k, 2, 2)), np.empty((n, k, 2)), np.empty((n, k, 2, 2))]
    kernels.robot_moments(pts, log_wr, got[0], got[1])
    twins.robot_moments(pts, log_wr, got[2], got[3])
    np.testing.assert_allclose(got[0], got[2], rtol=1e-12)
    np.testing.assert_allclose(got[1], got[3], rtol=1e-10)


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_gate_bounds_equal_twin_exactly(k):
    """The outlier gate's farthest-corner and pair distances against the twin's plain maxima,
    bit for bit: the same libm hypot and the same ``sqrt(dx * dx + dy * dy)`` (no FMA
    contraction in either), so the kernel's shortlist of near-largest squared distances
    must pick exactly the twin's maximum. Particles inside and far outside the area, and
    near-ties (one particle plus offsets of a few ulp) where the shortlist decides."""
    rng = np.random.default_rng(100 + k)
    k1, k2 = pair_indices(k)
    area = (0.0, 0.0, 150.0, 150.0)
    for n_env, m_r in [(1, 1), (1, 2), (3, 3), (2, 7), (4, 64), (2, 501)]:
        robots = rng.uniform(-30, 180, (n_env, m_r, k, 2))
        robots[0, :, 0] = robots[0, 0, 0] * (1 + rng.integers(-4, 5, (m_r, 2)) * 2.0**-52)  # near-ties
        if n_env > 1:
            robots[1] *= 1e3  # far outside the area
        r_src, r_rr = np.full((n_env, k), np.nan), np.full((n_env, len(k1)), np.nan)
        t_src, t_rr = np.full((n_env, k), np.nan), np.full((n_env, len(k1)), np.nan)
        kernels.gate_bounds(robots, k1, k2, *area, r_src, r_rr)
        twins.gate_bounds(robots, k1, k2, *area, t_src, t_rr)
        np.testing.assert_array_equal(r_src, t_src)
        np.testing.assert_array_equal(r_rr, t_rr)
        assert np.all(r_src >= np.hypot(150.0, 150.0) / 2) and np.all(r_rr >= 0.0)  # written, and plausible
        if k > 1:  # the pair half holds distances between distinct particle clouds
            assert np.all(r_rr > 0.0)


@pytest.mark.parametrize("k", [1, 2, 3, 5])
@pytest.mark.parametrize("layout", ["rbpf", "two_stage"])
@pytest.mark.parametrize("sigma_s", [0.3, 0.0])
def test_predict_batch_equals_twin_and_draws_what_numpy_draws(k, layout, sigma_s):
    """The batched prediction against its twin on generators of the same seeds, bit for bit:
    only the envs listed move (in their order, one listed twice moves twice), each drawing
    from its own generator as numpy does and leaving it where numpy leaves it (both the
    inline PCG64 path and the function-pointer one); no source draws with ``sigma_s = 0``;
    the source blocks as the filters pass them (RBPF: a transposed view of the store)."""
    rng = np.random.default_rng(200 + k)
    n_env, m_r, r, s = 5, 2 + 3 * k, 4, 6
    robots = rng.uniform(0, 150, (n_env, m_r, k, 2))
    store = rng.uniform(0, 150, (2, n_env, r, s) if layout == "rbpf" else (n_env, r, s, 2))
    controls = rng.uniform(-1, 1, (n_env, k, 2))
    moving = rng.choice([0.0, 0.5, 1.0], (n_env, k))
    envs = np.array([3, 0, 4, 3], dtype=np.intp)
    kinds = [np.random.PCG64, np.random.MT19937, np.random.PCG64, np.random.Philox, np.random.PCG64DXSM]
    table = Generators([np.random.Generator(b(10 * k + e)) for e, b in enumerate(kinds)])
    same = [np.random.Generator(b(10 * k + e)) for e, b in enumerate(kinds)]
    r1, s1, r2, s2 = robots.copy(), store.copy(), robots.copy(), store.copy()

    def blocks(x):
        return x.transpose(1, 0, 2, 3) if layout == "rbpf" else x

    kernels.predict_batch(table, envs, r1, controls, moving, 0.2, blocks(s1), sigma_s)
    twins.predict_batch(same, envs, r2, controls, moving, 0.2, blocks(s2), sigma_s)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(s1, s2)
    for g, h in zip(table, same, strict=True):  # left at the same states
        np.testing.assert_array_equal(g.integers(0, 2**63, 3), h.integers(0, 2**63, 3))
    still = [1, 2]  # not listed: untouched
    np.testing.assert_array_equal(r1[still], robots[still])
    np.testing.assert_array_equal(blocks(s1)[still], blocks(store)[still])
    moved = robots[0] + controls[0]  # env 0 once: the control plus noise only where a robot moves
    np.testing.assert_array_equal(r1[0][:, moving[0] == 0], moved[:, moving[0] == 0])
    if np.any(moving[0]):
        assert not np.array_equal(r1[0][:, moving[0] > 0], moved[:, moving[0] > 0])
    assert np.array_equal(blocks(s1)[0], blocks(store)[0]) == (sigma_s == 0)


@pytest.mark.parametrize("layout", ["rbpf", "two_stage"])
def test_predict_particles_draws_what_numpy_draws(layout):
    """The compiled prediction consumes the generator exactly as numpy does and leaves it there."""
    robots = np.random.default_rng(0).normal(size=(6, 2, 2))
    store = np.random.default_rng(1).normal(size=(2, 3, 6, 4) if layout == "rbpf" else (3, 1, 24, 2))
    block = store[:, 1] if layout == "rbpf" else store[1]
    c = np.array([[0.6, 0.8], [0.0, 0.0]])
    moving = np.array([1.0, 0.0])
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    r1, s1 = robots.copy(), store.copy()
    r2, s2 = robots.copy(), store.copy()
    blk1 = s1[:, 1] if layout == "rbpf" else s1[1]
    blk2 = s2[:, 1] if layout == "rbpf" else s2[1]
    kernels.predict_particles(a, r1, c, moving, 0.2, blk1, 0.3)
    twins.predict_particles(b, r2, c, moving, 0.2, blk2, 0.3)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(s1, s2)
    assert a.bit_generator.state == b.bit_generator.state
    assert block.shape == blk1.shape


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.MT19937, np.random.Philox, np.random.PCG64DXSM])
def test_standard_normals_are_numpys(bit_generator):
    """The compiled ziggurat draws numpy's very numbers (signs of zeros included) and leaves the
    generator where numpy leaves it: 10^6 draws (some 15,000 leave the fast path, 250 to the tail)
    in pieces of several shapes, the batch call too."""
    for seed in range(3):
        a, b = np.random.Generator(bit_generator(seed)), np.random.Generator(bit_generator(seed))
        for shape in [(1,), (7,), (3, 5, 2), (10**6,)]:
            got, ref = np.empty(shape), np.empty(shape)
            kernels.standard_normals(a, got)
            twins.standard_normals(b, ref)
            np.testing.assert_array_equal(got, ref)
            np.testing.assert_array_equal(np.signbit(got), np.signbit(ref))
            np.testing.assert_array_equal(a.integers(0, 2**63, 3), b.integers(0, 2**63, 3))  # left at the same state
    kinds = [np.random.PCG64, bit_generator, np.random.PCG64, bit_generator]  # the two paths in one batch
    rngs = [np.random.Generator(b(s)) for s, b in enumerate(kinds)]
    same = [np.random.Generator(b(s)) for s, b in enumerate(kinds)]
    envs = np.array([2, 0, 3, 0])
    got, ref = np.empty((4, 4, 2)), np.empty((4, 4, 2))
    kernels.normals_batch(Generators(rngs), envs, got)
    twins.normals_batch(same, envs, ref)
    np.testing.assert_array_equal(got, ref)
    for r, q in zip(rngs, same):  # left at the same states
        np.testing.assert_array_equal(r.integers(0, 2**63, 3), q.integers(0, 2**63, 3))
    u, v = np.zeros((4, 9)), np.zeros((4, 9))
    kernels.draw_uniforms(Generators(rngs), np.array([9, 3, 0, 5]), u)
    twins.draw_uniforms(same, np.array([9, 3, 0, 5]), v)
    np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("batched, single", [(BatchedRBPF, RBPF), (BatchedTwoStage, TwoStageFilter)])
@pytest.mark.parametrize("k, thr", [(1, 1.0), (2, 1.0), (3, 1.0), (2, 0.5)])
def test_batched_filter_equals_single_filters_bit_for_bit(batched, single, k, thr):
    """N envs in one batch (with a partial update of two of them) give exactly what N single filters give."""
    cfg = SLASSConfig.paper(k, num_robot_particles=12, num_source_particles=9, resample_threshold=thr)
    n, p = 4, k * (k - 1) // 2
    rng = np.random.default_rng(k)
    batch = batched(cfg, [np.random.default_rng(s) for s in range(n)])
    singles = [single(cfg, np.random.default_rng(s)) for s in range(n)]
    for cycle in range(6):
        c = rng.uniform(-1, 1, (n, k, 2))
        c[:, 0] *= cycle % 3 != 0  # sometimes a stopped robot
        z_src, z_rr = rng.uniform(50, 150, (n, k)), rng.uniform(3, 10, (n, p))
        envs = [1, 3] if cycle == 4 else list(range(n))
        batch.predict(c, envs)
        batch.update(z_src[envs], z_rr[envs], envs=envs if cycle == 4 else None)
        for e in envs:
            singles[e].predict(c[e])
            singles[e].update(z_src[e], z_rr[e])
        means, covs = batch.source_estimates()
        for e, f in enumerate(singles):
            view = single.view(batch, e)
            np.testing.assert_array_equal(view.robot_particles, f.robot_particles)
            np.testing.assert_array_equal(view.source_particles, f.source_particles)
            np.testing.assert_array_equal(view.log_source_weights, f.log_source_weights)
            np.testing.assert_array_equal(means[e], f.source_estimate()[0])
            np.testing.assert_array_equal(covs[e], f.source_estimate()[1])
            assert view.health.as_dict() == f.health.as_dict()
            assert batch.rngs[e].bit_generator.state == f.rng.bit_generator.state
    with pytest.raises(RuntimeError, match="read-only"):
        single.view(batch, 0).update(z_src[0], z_rr[0])


def test_vectorised_exp_and_log_within_one_ulp_of_numpy():
    from numba import njit

    from slass_env.belief.vmath import vexp, vlog

    @njit
    def apply_exp(x, out):
        for i in range(x.shape[0]):
            out[i] = vexp(x[i])

    @njit
    def apply_log(x, out):
        for i in range(x.shape[0]):
            out[i] = vlog(x[i])

    rng = np.random.default_rng(0)
    x = np.concatenate([-rng.random(20000) * 50, -rng.random(2000) * 760, rng.random(2000) * 709, [0.0, -np.inf]])
    got = np.empty_like(x)
    apply_exp(x, got)
    ref = np.exp(x)
    normal = ref > 1e-300
    assert np.max(np.abs(got - ref)[normal] / np.spacing(ref[normal])) <= 1.0
    assert np.max(np.abs(got - ref)[~normal]) < 1e-307 and got[-1] == 0.0
    y = np.concatenate([rng.random(20000) * 1e4 + 1e-3, 10 ** rng.uniform(-299, 299, 2000), [1.0, 2.0, np.sqrt(2)]])
    got = np.empty_like(y)
    apply_log(y, got)
    ref = np.log(y)
    nz = ref != 0
    assert np.max(np.abs(got - ref)[nz] / np.spacing(np.abs(ref[nz]))) <= 1.0 and got[-3] == 0.0


def test_generator_table_keeps_streams_in_step_and_pickles():
    """A :class:`Generators` table's streams (numpy's ``ctypes`` addresses) follow every
    replacement; the batch kernels draw from the generator now in the slot (numpy's
    numbers); a pickled table draws on where it was."""
    import ctypes
    import pickle

    table = Generators([np.random.default_rng(s) for s in range(3)])
    c = table[2].bit_generator.ctypes
    assert list(table.streams[2]) == [c.state_address] + [
        ctypes.cast(f, ctypes.c_void_p).value for f in (c.next_uint64, c.next_double)
    ]
    table[1] = np.random.default_rng(11)
    assert list(table.streams[1]) == list(stream(table[1]))
    table[1] = np.random.Generator(np.random.MT19937(11))  # another bit generator: its own functions
    assert list(table.streams[1]) == list(stream(table[1])) and table.streams[1, 1] != table.streams[0, 1]
    table[1] = np.random.default_rng(11)
    u = np.zeros((3, 5))
    kernels.draw_uniforms(table, np.array([5, 0, 2]), u)
    ref = [np.random.default_rng(0).random(5), np.random.default_rng(2).random(2)]
    np.testing.assert_array_equal(u[0], ref[0])
    np.testing.assert_array_equal(u[2, :2], ref[1])
    assert not u[1].any() and not u[2, 2:].any()
    again = pickle.loads(pickle.dumps(table))
    assert [g.bit_generator.state for g in again] == [g.bit_generator.state for g in table]
    assert again.streams.tolist() == [list(stream(g)) for g in again] != table.streams.tolist()
    out1, out2 = np.empty((3, 4)), np.empty((3, 4))
    kernels.normals_batch(again, [0, 1, 2], out1)
    kernels.normals_batch(table, [0, 1, 2], out2)
    np.testing.assert_array_equal(out1, out2)
    with pytest.raises(TypeError, match="Generator"):
        table[0] = 3


def test_fresh_generators_through_the_kernels_keep_no_memory():
    """numba 0.68 keeps ~55 bytes for every ``Generator`` object it unboxes; the kernels take
    streams (numpy's ``ctypes`` addresses) instead, so 3000 fresh generators (one per episode of a long
    run) through them leave nothing behind."""
    import gc
    import tracemalloc

    robots, source = np.zeros((4, 2, 2)), np.zeros((3, 4, 2))
    c, moving = np.zeros((2, 2)), np.ones(2)

    def episode(seed):
        rng = np.random.default_rng(seed)
        kernels.predict_particles(rng, robots, c, moving, 0.1, source, 0.1)
        kernels.normals_batch(Generators([rng]), [0], np.empty((1, 3)))

    for s in range(200):  # warm-up: compilation, caches
        episode(s)
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for s in range(3000):
            episode(s)
        gc.collect()
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert grown < 16 * 1024, grown  # the Generator objects themselves would leave ~165 KB


def test_batch_kernels_reject_generator_indices_out_of_range():
    """Compiled code does not check indices: an env index past the table would read an
    address out of bounds and draw through (and write back into) stray memory, a crash
    (a numba typed list raised ``IndexError``). The batch kernels check first."""
    table = Generators([np.random.default_rng(0), np.random.Generator(np.random.MT19937(1))])
    import pickle

    before = pickle.dumps([g.bit_generator.state for g in table])
    with pytest.raises(IndexError):
        kernels.normals_batch(table, [0, 7], np.empty((2, 4)))
    with pytest.raises(IndexError):
        kernels.normals_batch(table, [0, 1], np.empty((1, 4)))
    with pytest.raises(IndexError):
        kernels.draw_uniforms(table, np.array([1, 1, 1]), np.zeros((3, 2)))
    with pytest.raises(IndexError):
        kernels.draw_uniforms(table, np.array([1, 3]), np.zeros((2, 2)))
    robots, c, moving, source = np.zeros((2, 4, 2, 2)), np.zeros((2, 2, 2)), np.ones((2, 2)), np.zeros((2, 3, 4, 2))
    with pytest.raises(IndexError):
        kernels.predict_batch(table, np.array([2]), robots, c, moving, 0.1, source, 0.1)
    assert pickle.dumps([g.bit_generator.state for g in table]) == before  # nothing drawn
    out = np.empty((1, 4))
    kernels.normals_batch(table, [-2], out)  # as a list's index: the first
    np.testing.assert_array_equal(out[0], np.random.default_rng(0).standard_normal(4))


def test_kernels_refuse_arrays_they_cannot_run_over_in_one_pass():
    """The flat passes need C-contiguous outputs: a clear ValueError, not a numba error."""
    rng = np.random.default_rng(0)
    sx, sy, rx, ry, z, keep = random_rows(rng, k=2)
    acc = np.zeros((sx.shape[1], sx.shape[0])).T  # Fortran order
    with pytest.raises(ValueError, match="acc must be C-contiguous"):
        accumulate_range_loglik(acc, sx, sy, rx, ry, z, keep, RangeModel())
    a = rng.normal(size=(4, 6))
    with pytest.raises(ValueError, match="out_lin must be C-contiguous"):
        kernels.normalise_rows(a, a, 1.0, np.empty_like(a), np.empty((4, 12))[:, ::2])


def test_normals_compile_once_for_every_shape_and_refuse_what_they_cannot_fill():
    """The normals' kernels see their output flat (or as rows): one compiled specialisation
    serves outputs of every shape (each more would be another compilation on a first run);
    an output they cannot fill in place is a ValueError, with nothing drawn."""
    from slass_env.model import normals

    table = Generators([np.random.default_rng(s) for s in range(2)])
    for shape in [(2, 3), (2, 3, 2), (2, 1, 2, 2)]:
        got = np.empty(shape)
        kernels.normals_batch(table, [0, 1], got)
        ref = [np.random.default_rng(s).standard_normal(shape[1:]) for s in range(2)]
        np.testing.assert_array_equal(got, np.stack(ref))
        table = Generators([np.random.default_rng(s) for s in range(2)])
    for shape in [(4,), (2, 2), (1, 2, 3)]:
        got = np.empty(shape)
        kernels.standard_normals(np.random.default_rng(5), got)
        np.testing.assert_array_equal(got, np.random.default_rng(5).standard_normal(shape))
    assert len(normals._normals_batch.signatures) == 1
    assert len(normals._standard_normals.signatures) == 1
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    for bad in [np.empty((3, 4))[:, ::2], np.empty(4, dtype=np.float32), np.broadcast_to(np.empty(1), (4,))]:
        with pytest.raises(ValueError, match="writeable C-contiguous float64"):
            kernels.standard_normals(rng, bad)
        with pytest.raises(ValueError, match="writeable C-contiguous float64"):
            kernels.normals_batch([rng], [0], bad.reshape(1, -1) if bad.flags.c_contiguous else bad)
    assert rng.bit_generator.state == before
