"""The learned agents' compiled decision (:mod:`policies.learned.kernel`) against its readable
references: the NumPy MLP (:class:`policies.learned.policy.NumpyMLP`) to float32 rounding,
:func:`policies.projection.feasible_directions` bit for bit, and, for the shipped agents,
the NumPy path of :class:`policies.learned.policy.SB3Policy` and SB3's ``model.predict`` on real
env decisions."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from policies.learned.decision import MIN_DIRECTION_NORM
from policies.learned.kernel import (
    PackedMLP,
    _tanh,
    central_decision,
    central_directions,
    shared_decision,
    shared_directions,
)
from policies.learned.reference import NumpyMLP
from policies.projection import feasible_directions, feasible_directions_as_is

#: float32 rounding of the actions (in [-1, 1] or the bounds): the sums run in another order
F32_ATOL = 2e-6


def random_mlp(sizes, activation="tanh", squash=False, seed=0, out_bound=1.0):
    """A :class:`NumpyMLP` of random float32 weights, ``sizes`` = (inputs, hidden..., outputs)."""
    rng = np.random.default_rng(seed)
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        w = rng.normal(0, 1.5 / np.sqrt(n_in), (n_in, n_out)).astype(np.float32)
        b = rng.normal(0, 0.3, n_out).astype(np.float32)
        layers.append((w, b))
        if i < len(sizes) - 2:
            layers.append(activation)
    low = np.full(sizes[-1], -out_bound, dtype=np.float32)
    return NumpyMLP(layers, squash, low, -low)


@nb.njit
def _tanh_all(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = _tanh(x[i])
    return out


def ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.view(np.int32).astype(np.int64) - b.view(np.int32).astype(np.int64))


def test_vectorised_tanh_is_the_correctly_rounded_float32_tanh_within_one_ulp():
    rng = np.random.default_rng(0)
    edges = [0.0, -0.0, 2.0**-10, -(2.0**-10), np.nextafter(2.0**-10, 0), 1e-30, 1e-8, 0.5, 9.0, 19.99, 20.0, 25.0]
    x = np.concatenate([rng.normal(0, 3, 200_000), rng.normal(0, 1e-3, 20_000), np.linspace(-30, 30, 20_001), edges])
    x = x.astype(np.float32)
    exact = np.tanh(x.astype(np.float64)).astype(np.float32)
    mine = _tanh_all(x)
    assert ulps(mine, exact).max() <= 1 and np.mean(mine != exact) < 1e-4
    assert ulps(mine, np.tanh(x)).max() <= 1  # and numpy's own float32 tanh
    assert np.isnan(_tanh_all(np.array([np.nan], dtype=np.float32))[0])
    assert _tanh_all(np.array([40.0, -40.0], dtype=np.float32)).tolist() == [1.0, -1.0]


@pytest.mark.parametrize(
    "sizes, activation, squash",
    [
        ((12, 64, 64, 2), "tanh", False),  # the shipped agents' shape (K = 1)
        ((31, 64, 64, 6), "tanh", False),  # K = 3
        ((7, 16, 5, 33, 4), "relu", False),  # uneven widths, a hidden layer narrower than the input
        ((9, 32, 32, 4), "relu", True),  # SAC's squash
        ((5, 3), "tanh", False),  # one linear layer
    ],
)
def test_packed_forward_is_the_numpy_reference_to_float32_rounding(sizes, activation, squash):
    ref = random_mlp(sizes, activation, squash, seed=len(sizes), out_bound=1.0 if not squash else 2.5)
    packed = ref.packed()
    assert packed is not None and packed.num_inputs == sizes[0] and packed.num_outputs == sizes[-1]
    obs = np.random.default_rng(1).uniform(-3, 3, (500, sizes[0])).astype(np.float32)
    one = np.stack([packed.forward(o) for o in obs])
    assert one.dtype == np.float32
    np.testing.assert_allclose(one, ref(obs), rtol=0, atol=F32_ATOL * (2.5 if squash else 1.0))
    if not squash:  # some actions saturate at the bounds: the clip is the reference's
        assert np.all(np.abs(one) <= 1.0) and np.all(one == np.clip(one, ref.low, ref.high))


def test_layers_it_does_not_pack_keep_the_numpy_reference():
    w, b = np.ones((3, 4), np.float32), np.zeros(4, np.float32)
    w2, b2 = np.ones((4, 2), np.float32), np.zeros(2, np.float32)
    low, high = -np.ones(2, np.float32), np.ones(2, np.float32)
    assert PackedMLP.from_layers([(w, b), "tanh", (w2, b2)], False, low, high) is not None
    for layers in (
        ["tanh", (w, b), (w2, b2)],  # an activation first
        [(w, b), "tanh", "relu", (w2, b2)],  # two in a row
        [(w, b), "gelu", (w2, b2)],  # unknown
        [(w, b), (w, b)],  # shapes that do not chain
        [],
    ):
        assert PackedMLP.from_layers(layers, False, low, high) is None
    assert PackedMLP.from_layers([(w, b)], False, low, high) is None  # bounds of another size
    pre = NumpyMLP([(w, b)], False, -np.ones(4, np.float32), np.ones(4, np.float32), pre=lambda x: x)
    assert pre.packed() is None  # a features extractor: NumPy only


def test_central_directions_zero_the_stopped_robots_and_refuse_other_sizes():
    ref = random_mlp((21, 64, 64, 4))
    packed = ref.packed()
    obs = np.random.default_rng(2).uniform(-2, 2, 21).astype(np.float32)
    action = packed.forward(obs).astype(np.float64).reshape(2, 2)
    for stopped in ([False, False], [True, False], [True, True]):
        stopped = np.array(stopped)
        d = central_directions(obs, packed.params, packed.layout, stopped)
        assert d.dtype == np.float64 and d.shape == (2, 2)
        np.testing.assert_array_equal(d, np.where(stopped[:, None], 0.0, action))
    with pytest.raises(ValueError, match="observation"):
        central_directions(obs[:-1], packed.params, packed.layout, np.zeros(2, bool))
    with pytest.raises(ValueError, match="stopped"):
        central_directions(obs, packed.params, packed.layout, np.zeros(3, bool))
    with pytest.raises(ValueError, match="positions"):
        central_decision(obs, packed.params, packed.layout, np.zeros(2, bool), np.zeros((3, 2)), 4.0, 1.0, 1.0, 1e-8)
    with pytest.raises(ValueError, match="values"):
        packed.forward(obs[:5])


def _projection_cases(seed: int, n: int):
    """(positions, directions, moving, d_min, step, margin): spread teams (feasible as they are)
    and huddled ones (projected), with stopped robots and zero directions."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        k = 1 + i % 4
        spread = 3.0 if i % 3 == 0 else 30.0
        positions = rng.uniform(0, spread, (k, 2))
        directions = rng.normal(0, 1, (k, 2)) * rng.choice([1e-3, 1.0, 7.0], (k, 1))
        if i % 5 == 0:
            directions[0] = 0.0
        moving = rng.random(k) < 0.8
        yield positions, directions, moving, 4.0, rng.choice([1.0, 0.7]), rng.choice([0.0, 0.5, 1.0])


def test_feasible_directions_as_is_is_feasible_directions_bit_for_bit():
    outcomes = set()
    for positions, directions, moving, d_min, step, margin in _projection_cases(0, 400):
        out = np.empty_like(directions)
        as_is = feasible_directions_as_is(positions, directions, moving, d_min, step, margin, out)
        expected, feasible = feasible_directions(positions, directions, moving, d_min, step, margin=margin)
        outcomes.add(as_is)
        if as_is:  # the usual case: the same actions, to the bit
            assert feasible and np.array_equal(out, expected) and np.array_equal(np.signbit(out), np.signbit(expected))
        else:  # it needs the projection: out holds the unprojected actions
            norm = np.linalg.norm(directions, axis=1, keepdims=True)
            unprojected = np.where(moving[:, None], step * directions / np.where(norm > 0, norm, 1.0), 0.0) / step
            np.testing.assert_array_equal(out, unprojected)
    assert outcomes == {True, False}


def test_central_decision_is_the_numpy_path_of_sb3_policy():
    """Network, stopped rows, moving flags, projection: as :meth:`SB3Policy._act`'s NumPy path."""
    ref = random_mlp((31, 64, 64, 6), seed=3)
    packed = ref.packed()
    rng = np.random.default_rng(4)
    done_seen = set()
    for i in range(300):
        obs = rng.uniform(-2, 2, 31).astype(np.float32)
        stopped = rng.random(3) < 0.2
        positions = rng.uniform(0, 6.0 if i % 2 else 40.0, (3, 2))
        out, done = central_decision(obs, packed.params, packed.layout, stopped, positions, 4.0, 1.0, 1.0, 1e-8)
        directions = central_directions(obs, packed.params, packed.layout, stopped)
        moving = ~stopped & (np.linalg.norm(directions, axis=1) > MIN_DIRECTION_NORM)
        expected, _ = feasible_directions(positions, directions, moving, 4.0, 1.0, margin=1.0)
        done_seen.add(done)
        np.testing.assert_array_equal(out, expected if done else directions)
    assert done_seen == {True, False}


def test_shared_kernels_are_the_numpy_reference_row_by_row_and_refuse_other_sizes():
    """A per-robot network on each moving robot's row (the reference runs the batch, then
    zeroes the stopped rows); the projection's usual case as the central decision's."""
    ref = random_mlp((17, 64, 64, 2), seed=5)
    packed = ref.packed()
    rng = np.random.default_rng(6)
    done_seen = set()
    for i in range(300):
        k = 1 + i % 5
        x = rng.uniform(-2, 2, (k, 17)).astype(np.float32)
        stopped = rng.random(k) < 0.2
        expected = np.where(stopped[:, None], 0.0, ref(x).astype(np.float64))
        directions = shared_directions(x, packed.params, packed.layout, stopped)
        assert directions.dtype == np.float64 and directions.shape == (k, 2)
        np.testing.assert_allclose(directions, expected, rtol=0, atol=F32_ATOL)
        assert np.array_equal(directions[stopped], np.zeros((stopped.sum(), 2)))
        positions = rng.uniform(0, 6.0 if i % 2 else 40.0, (k, 2))
        out, done = shared_decision(x, packed.params, packed.layout, stopped, positions, 4.0, 1.0, 1.0, 1e-8)
        moving = ~stopped & (np.linalg.norm(directions, axis=1) > MIN_DIRECTION_NORM)
        projected, _ = feasible_directions(positions, directions, moving, 4.0, 1.0, margin=1.0)
        done_seen.add(done)
        np.testing.assert_array_equal(out, projected if done else directions)
    assert done_seen == {True, False}
    x, stopped = np.zeros((3, 17), np.float32), np.zeros(3, bool)
    with pytest.raises(ValueError, match="one observation row per robot"):
        shared_directions(x, packed.params, packed.layout, np.zeros(2, bool))
    with pytest.raises(ValueError, match="observation's length"):
        shared_directions(x[:, :-1].copy(), packed.params, packed.layout, stopped)
    with pytest.raises(ValueError, match="positions"):
        shared_decision(x, packed.params, packed.layout, stopped, np.zeros((2, 2)), 4.0, 1.0, 1.0, 1e-8)
    central = random_mlp((17, 64, 6)).packed()
    with pytest.raises(ValueError, match="two outputs"):
        shared_directions(x, central.params, central.layout, stopped)


# ------------------------------------------------------------------ the shipped agents
def _episode_decisions(k: int, cycles: int, seed: int = 0):
    """Decisions of a seeded paper-config episode (K = 3 with fewer particles), driven by the agent."""
    from policies import make
    from slass_env import SLASSConfig

    config = SLASSConfig.paper(k) if k < 3 else SLASSConfig.paper(3, num_robot_particles=60, num_source_particles=60)
    yield from _decisions_of(make("learned", num_robots=k), config, cycles, seed)


def _decisions_of(driver, config, cycles: int, seed: int):
    """The decisions of ``driver``'s seeded episode of ``config`` (at most ``cycles``)."""
    from policies import Decision
    from slass_env.envs.gym_env import SLASSEnv

    env = SLASSEnv(config=driver.episode_config(config))
    obs, _ = env.reset(seed=seed)
    driver.reset(env.config, seed=seed)
    for _ in range(cycles):
        d = Decision.from_env(env, obs)
        yield d
        obs, _, term, trunc, _ = env.step(driver.act(d).ravel())
        if term or trunc:
            return


@pytest.mark.parametrize("k", [1, 2, 3])
def test_shipped_agents_decide_as_their_numpy_path_and_sb3_predict(k):
    pytest.importorskip("stable_baselines3")
    from policies import make

    fast = make("learned", num_robots=k)
    numpy_path = make("learned", num_robots=k, kernel=False)
    torch_path = make("learned", num_robots=k, kernel=False)
    torch_path._forward = None  # the path of a network that is not a plain MLP: SB3's model.predict
    assert fast._kernel is not None and torch_path._kernel is None and torch_path._forward is None
    for d in _episode_decisions(k, 40):
        a = fast.act(d)
        b = numpy_path.act(d)
        c = torch_path.act(d)
        assert a.shape == (k, 2) and a.dtype == np.float64
        np.testing.assert_allclose(a, b, rtol=0, atol=F32_ATOL)
        np.testing.assert_allclose(a, c, rtol=0, atol=F32_ATOL)
        assert fast.last_feasible == numpy_path.last_feasible


class _Huddle:
    """A belief whose robot estimates are closer than d_min: the projection has work to do."""

    def __init__(self, positions):
        self.positions = positions

    def robot_estimate(self):
        return self.positions.copy(), np.zeros((len(self.positions), 2, 2))

    def source_estimate(self):  # far from the huddle: no approach slot is taken (the K = 3 agent has them)
        return np.array([100.0, 100.0]), np.eye(2)


def test_a_decision_that_needs_the_projection_is_the_numpy_paths():
    pytest.importorskip("stable_baselines3")
    from dataclasses import replace

    from policies import make

    fast = make("learned", num_robots=3)
    numpy_path = make("learned", num_robots=3, kernel=False)
    kernel, feasible = fast._kernel, set()
    for i, d in enumerate(_episode_decisions(3, 6)):
        positions = np.array([[10.0, 10.0], [12.0, 10.0], [10.0, 12.5 + 0.1 * i]])
        args = (d.stopped, positions, 4.0, 1.0, 1.0, MIN_DIRECTION_NORM)
        _, done = central_decision(d.observation, kernel.params, kernel.layout, *args)
        assert not done  # the kernel hands the decision to feasible_directions
        huddled = replace(d, belief=_Huddle(positions))
        a, b = fast.act(huddled), numpy_path.act(huddled)
        feasible.add(fast.last_feasible)
        np.testing.assert_allclose(a, b, rtol=0, atol=F32_ATOL)
        assert fast.last_feasible == numpy_path.last_feasible
    assert feasible == {True, False}  # the projection succeeds, or cannot keep d_min from so close
    stopped = replace(huddled, stopped=np.array([True, False, True]))
    assert np.array_equal(fast.act(stopped)[[0, 2]], np.zeros((2, 2)))


def test_the_kernel_is_used_only_for_deterministic_agents_unless_turned_off():
    pytest.importorskip("stable_baselines3")
    from policies import make

    assert make("learned", num_robots=2)._kernel is not None
    assert make("learned", num_robots=2, kernel=False)._kernel is None
    assert make("learned", num_robots=2, deterministic=False)._kernel is None


def test_the_compiled_act_keeps_the_base_classs_reset_rules_and_each_configs_projection():
    """``SB3Policy.act`` skips the base class's checks only for the config object it planned
    for and a cycle that has not gone back: another config (here another d_min) or an earlier
    cycle resets the policy and decides with that config, as a fresh policy does; setting an
    option (the projection, its margin, the slots) plans the next decision again."""
    pytest.importorskip("stable_baselines3")
    from dataclasses import replace

    from policies import make

    policy = make("learned", num_robots=3)
    resets = []
    reset = policy.reset
    policy.reset = lambda config, seed=None: (resets.append(config), reset(config, seed))
    decisions = list(_episode_decisions(3, 5))
    for d in decisions:
        policy.act(d)
    assert len(resets) == 1 and policy._plan is not None and policy._plan.config is decisions[0].config
    assert "shared_kernel" not in policy.describe()  # a central agent's trials keep their identity
    resets.clear()
    policy.act(decisions[1])  # the cycle went back: reset, then the same decision as a fresh policy's
    assert len(resets) == 1
    spread = _Huddle(np.array([[10.0, 10.0], [20.0, 10.0], [10.0, 20.0]]))  # 10-14 m apart
    wide = decisions[-1].config.replace(d_min=30.0)  # every pair closer than this: the projection acts
    d_wide, d_usual = replace(decisions[-1], config=wide, belief=spread), replace(decisions[-1], belief=spread)
    a = policy.act(d_wide)
    assert len(resets) == 2 and resets[-1] is wide and policy._plan.config is wide
    fresh = make("learned", num_robots=3)
    np.testing.assert_array_equal(a, fresh.act(d_wide))
    usual = fresh.act(d_usual)
    assert not np.allclose(a, usual)  # d_min is the config's, not the planned one's
    np.testing.assert_array_equal(policy.act(d_usual), usual)
    policy.project = False  # an option set between decisions: the next one is planned again
    raw = make("learned", num_robots=3, project=False)
    np.testing.assert_array_equal(policy.act(d_usual), raw.act(d_usual))
    policy.project, policy.separation_margin = True, 0.0
    no_margin = make("learned", num_robots=3, separation_margin=0.0)
    np.testing.assert_array_equal(policy.act(d_usual), no_margin.act(d_usual))


class _Counting:
    """A belief that counts the estimates read from it."""

    def __init__(self):
        self.reads = 0

    def robot_estimate(self):
        self.reads += 1
        return np.array([[1.0, 2.0], [3.0, 4.0]]), np.zeros((2, 2, 2))

    def source_estimate(self):
        self.reads += 1
        return np.array([5.0, 6.0]), np.eye(2)


def test_a_decisions_estimates_are_its_beliefs_read_once_and_only_when_needed():
    pytest.importorskip("stable_baselines3")  # the learned agent at the end
    from dataclasses import replace

    from policies import Decision, make

    d = next(_episode_decisions(2, 1))  # from_env: read when the decision is made
    r_mean, r_cov = d.belief.robot_estimate()
    s_mean, s_cov = d.belief.source_estimate()
    for got, want in zip((*d.robot_estimate, *d.source_estimate), (r_mean, r_cov, s_mean, s_cov)):
        assert np.array_equal(got, want) and got.dtype == want.dtype
    counting = _Counting()
    by_hand = replace(d, belief=counting)  # another belief: its own estimates
    assert counting.reads == 0
    assert np.array_equal(by_hand.robot_estimate[0], [[1.0, 2.0], [3.0, 4.0]])
    assert np.array_equal(by_hand.source_estimate[0], [5.0, 6.0])
    by_hand.robot_estimate, by_hand.source_estimate  # noqa: B018
    assert counting.reads == 2  # once each
    # a policy that reads only the observation needs no belief at all
    no_belief = Decision(d.observation, d.agent_observations, None, d.stopped, d.cycle, d.config)
    raw = make("sb3", model="mi_imitation_K2")
    np.testing.assert_array_equal(raw.act(no_belief), make("sb3", model="mi_imitation_K2").act(d))


def _shared_episode_decisions(k: int, cycles: int, seed: int = 0):
    """Decisions of a seeded small-filter episode of K robots, driven by the any-K agent on its NumPy path."""
    from policies import make
    from slass_env import SLASSConfig

    driver = make("sb3", model="mi_imitation_any_K", project=True, separation_margin=1.0, approach=True, kernel=False)
    config = SLASSConfig(num_robots=k, num_robot_particles=40, num_source_particles=40)
    yield from _decisions_of(driver, config, cycles, seed)


@pytest.mark.parametrize("k", [1, 2, 4])
def test_the_any_k_agent_decides_as_its_numpy_path_with_projection_and_slots(k):
    pytest.importorskip("stable_baselines3")
    from dataclasses import replace

    from policies import make

    options = {"model": "mi_imitation_any_K", "project": True, "separation_margin": 1.0, "approach": True}
    fast, numpy_path = make("sb3", **options), make("sb3", **options, kernel=False)
    assert fast._kernel is not None and numpy_path._kernel is None
    assert fast.describe()["shared_kernel"] and "shared_kernel" not in numpy_path.describe()
    decisions = []
    for d in _shared_episode_decisions(k, 400):  # each compared while its belief is the episode's
        decisions.append(d)
        if len(decisions) % 4 == 1:
            _same_decision(fast, numpy_path, d)
            assert fast._plan is not None and fast._plan.kernel is shared_decision  # the shared kernel decided
    assert 50 < len(decisions) < 400  # it reached the source, so the slots' zone is in it too
    assert k == 1 or decisions[-1].stopped.any()  # and decisions with stopped robots
    huddle = np.array([[10.0, 10.0], [12.0, 10.0], [10.0, 12.5], [13.0, 13.0]])[:k]
    for d in decisions[:6]:
        _same_decision(fast, numpy_path, replace(d, belief=_Huddle(huddle)))


def _same_decision(fast, numpy_path, d):
    """The kernel's decision is the NumPy path's: the network's directions to float32
    rounding; the projected ones as well, scaled by the unit-norm projection's 1 / |action|."""
    a, b = fast.act(d), numpy_path.act(d)
    assert a.shape == b.shape and a.dtype == np.float64
    raw = np.linalg.norm(numpy_path._predict(np.array(d.agent_observations, dtype=np.float32)), axis=1)
    smallest = float(np.min(raw[~d.stopped], initial=1.0))
    np.testing.assert_allclose(a, b, rtol=0, atol=F32_ATOL * max(1.0, 2.0 / max(smallest, 1e-3)))
    assert fast.last_feasible == numpy_path.last_feasible
    assert np.array_equal(a[d.stopped], np.zeros((d.stopped.sum(), 2)))
