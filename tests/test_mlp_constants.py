"""A central agent's network compiled with its weights as constants (:mod:`policies.mlp_constants`)
against the generic kernel (:mod:`policies.mlp_kernel`, itself tested against the NumPy
reference): the same directions and projected decisions bit for bit, for the shipped agents
and for networks of other depths, activations and bounds; and the agents' decisions through
it (:class:`policies.sb3_policy.SB3Policy`) equal to the generic kernel's over whole episodes."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

from policies.mlp_constants import MAX_HIDDEN, constant_kernels
from policies.mlp_kernel import PackedMLP, central_decision, central_directions, shared_decision, shared_directions

pytest.importorskip("stable_baselines3")  # the shipped agents load through it


def network(sizes, activations, squash=False, last=None, seed=0, bound=1.0) -> PackedMLP:
    """A packed MLP of random float32 weights: ``sizes`` (inputs, hidden..., outputs), one
    activation (``"tanh"``, ``"relu"`` or None) per hidden layer, ``last`` after the output layer."""
    rng = np.random.default_rng(seed)
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append((rng.normal(0, 1.5 / np.sqrt(n_in), (n_in, n_out)), rng.normal(0, 0.3, n_out)))
        act = activations[i] if i < len(activations) else last
        if act is not None:
            layers.append(act)
    n = sizes[-1]
    low, high = -bound * np.linspace(0.5, 1.5, n), bound * np.linspace(1.2, 0.4, n)  # per output, asymmetric
    packed = PackedMLP.from_layers(layers, squash, low, high)
    assert packed is not None
    return packed


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """The same float64 values bit for bit, signed zeros included; a NaN (of a non-finite
    input) equals a NaN, whatever its sign bit (vectorised and scalar code set it apart)."""
    if a.shape != b.shape:
        return False
    nan = np.isnan(a)
    return np.array_equal(nan, np.isnan(b)) and a[~nan].tobytes() == np.asarray(b, dtype=np.float64)[~nan].tobytes()


def assert_same_as_the_generic_kernel(net: PackedMLP, cases: int = 200, seed: int = 1) -> None:
    """Every kernel of ``constant_kernels(net)`` against ``central_directions`` / ``central_decision``."""
    kernels = constant_kernels(net)
    assert kernels is not None and kernels.num_inputs == net.num_inputs
    k = kernels.num_robots
    rng = np.random.default_rng(seed)
    outcomes = set()
    for i in range(cases):
        x = (rng.normal(0, 1, net.num_inputs) * rng.choice([0.1, 1.0, 30.0])).astype(np.float32)
        if i % 17 == 5:  # non-finite inputs, and the signed zero
            x[rng.integers(0, x.size, 3)] = rng.choice([np.nan, np.inf, -np.inf, -0.0], 3)
        stopped = rng.random(k) < (0.0 if i % 3 == 0 else 0.3)
        expected = central_directions(x, net.params, net.layout, stopped)
        out = np.full((k, 2), np.nan)
        kernels.directions_stopped(x, stopped, out)
        assert same_bits(out, expected)
        if not stopped.any():
            out[:] = np.nan
            kernels.directions(x, out)
            assert same_bits(out, expected)
            out[:] = np.nan
            kernels.direct_directions(x, out)  # the compiled function itself, as the K = 1 agent calls it
            assert same_bits(out, expected)
        positions = rng.uniform(0, 5.0 if i % 2 else 60.0, (k, 2))
        args = (positions, 4.0, rng.choice([1.0, 0.7]), rng.choice([0.0, 1.0]), 1e-8)
        projected, done = central_decision(x, net.params, net.layout, stopped, *args)
        out[:] = np.nan
        assert kernels.decision(x, stopped, args[0], out, *args[1:]) == done
        assert same_bits(out, projected)
        outcomes.add(done)
    assert outcomes == ({True} if k == 1 else {True, False})  # the projection's usual case and the other


@pytest.mark.parametrize("k", [1, 2, 3])
def test_the_shipped_agents_networks_are_the_generic_kernels_bit_for_bit(k):
    from policies import make

    assert_same_as_the_generic_kernel(make("learned", num_robots=k)._kernel, seed=k)


@pytest.mark.parametrize(
    "sizes, activations, squash, last",
    [
        ((9, 16, 5, 24, 6), ("relu", None, "tanh"), True, None),  # three hidden layers (one linear), SAC's squash
        ((7, 32, 4), ("relu",), False, "tanh"),  # one hidden layer, an activation after the output layer
        ((6, 12, 10, 2), ("tanh", "relu"), True, "relu"),  # the squash after an activation after the output layer
    ],
)
def test_other_depths_activations_and_bounds_are_the_generic_kernels_bit_for_bit(sizes, activations, squash, last):
    assert_same_as_the_generic_kernel(network(sizes, activations, squash, last, seed=len(sizes), bound=2.5))


def test_a_per_robot_networks_rows_are_the_generic_shared_kernels_bit_for_bit():
    """The any-K agent's network on each moving robot's row, with and without the projection."""
    from policies import make

    net = make("sb3", model="dagger_shared")._kernel
    kernels = constant_kernels(net)
    rng = np.random.default_rng(7)
    outcomes = set()
    for i in range(200):
        k = 1 + i % 5
        x = (rng.normal(0, 1, (k, net.num_inputs)) * rng.choice([0.1, 1.0, 30.0])).astype(np.float32)
        stopped = rng.random(k) < 0.25
        out = np.full((k, 2), np.nan)
        kernels.rows(x, stopped, out)
        assert np.array_equal(out, shared_directions(x, net.params, net.layout, stopped))
        positions = rng.uniform(0, 5.0 if i % 2 else 60.0, (k, 2))
        projected, done = shared_decision(x, net.params, net.layout, stopped, positions, 4.0, 1.0, 1.0, 1e-8)
        out[:] = np.nan
        assert kernels.rows_decision(x, stopped, positions, out, 4.0, 1.0, 1.0, 1e-8) == done
        assert np.array_equal(out, projected)
        outcomes.add(done)
    assert outcomes == {True, False}
    with pytest.raises(ValueError, match="one observation row"):
        kernels.rows(x, np.zeros(k + 1, bool), out)
    central = constant_kernels(make("learned", num_robots=2)._kernel)
    with pytest.raises(ValueError, match="two outputs"):
        central.rows(np.zeros((2, central.num_inputs), np.float32), np.zeros(2, bool), np.empty((2, 2)))


def test_the_kernel_option_chooses_the_constant_kernels_the_generic_or_neither(tmp_path):
    """True: the constant kernels for a shipped agent, the generic kernel for any other file
    (a checkpoint of a sweep or of training compiles nothing of its own); one set of
    constant kernels per network and process."""
    import shutil

    from policies import make
    from policies.sb3_policy import MODELS_DIR

    shipped = make("learned", num_robots=1)
    assert shipped._constants is not None and shipped._constants is make("learned", num_robots=1)._constants
    for suffix in (".pt", ".json"):
        shutil.copy(MODELS_DIR / f"dagger_K1{suffix}", tmp_path / f"mine{suffix}")
    mine = tmp_path / "mine.pt"
    assert make("sb3", model=mine)._constants is None and make("sb3", model=mine)._kernel is not None
    assert make("sb3", model=mine, kernel="constants")._constants is shipped._constants  # the same network
    generic = make("learned", num_robots=1, kernel="generic")
    assert generic._constants is None and generic._kernel is not None
    numpy_path = make("learned", num_robots=1, kernel=False)
    assert numpy_path._constants is None and numpy_path._kernel is None
    for bad in ("constant", "numba", ""):
        with pytest.raises(ValueError, match="kernel must be True, False, 'constants' or 'generic'"):
            make("learned", num_robots=1, kernel=bad)


def test_kernels_that_differ_from_the_generic_ones_are_not_used():
    """A cache entry holding another network's code (numba's cache race) or code of an older
    source is caught by the first check, and the agent decides on the generic kernel."""
    from policies import make
    from policies.mlp_constants import ConstantKernels

    policy = make("learned", num_robots=2)
    other = constant_kernels(network((policy._kernel.num_inputs, 8, 4), ("tanh",), seed=9))
    real = policy._constants
    names = ("directions", "directions_stopped", "decision", "rows", "rows_decision")
    policy._constants = ConstantKernels(real.net, {name: getattr(other, name) for name in names})
    assert not policy._constants.ready(("decision",)) and real.ready(("decision",))
    d, expected = next(_episode(make("learned", num_robots=2, kernel="generic"), 2, seed=4))
    with pytest.warns(RuntimeWarning, match="stale or damaged numba cache"):
        np.testing.assert_array_equal(policy.act(d), expected)
    assert policy._constants is None and policy._plan.kernel is central_decision


def test_networks_it_does_not_compile_keep_the_generic_kernel():
    assert constant_kernels(network((5, 4), ())) is None  # no hidden layer
    assert constant_kernels(network((5, *[8] * (MAX_HIDDEN + 1), 4), ("tanh",) * (MAX_HIDDEN + 1))) is None
    assert constant_kernels(network((5, 8, 3), ("tanh",))) is None  # an odd number of outputs: not (K, 2)


def test_the_kernels_refuse_arrays_of_other_sizes():
    from policies import make

    kernels = make("learned", num_robots=2)._constants
    x, stopped, out = np.zeros(kernels.num_inputs, np.float32), np.zeros(2, bool), np.empty((2, 2))
    with pytest.raises(ValueError, match="observation's length"):
        kernels.directions(x[:-1].copy(), out)
    with pytest.raises(ValueError, match="out must be"):
        kernels.directions(x, np.empty((3, 2)))
    with pytest.raises(ValueError, match="one flag"):
        kernels.directions_stopped(x, np.zeros(3, bool), out)
    with pytest.raises(ValueError, match="positions"):
        kernels.decision(x, stopped, np.zeros((3, 2)), out, 4.0, 1.0, 0.5, 1e-8)


# ------------------------------------------------------------------ through SB3Policy
def _episode(policy, k: int, seed: int, cycles: int = 400):
    """(decision, action) of the policy's seeded episode (K = 3 with fewer particles)."""
    from policies import Decision
    from slass_env import SLASSConfig
    from slass_env.envs.gym_env import SLASSEnv

    config = SLASSConfig.paper(k) if k < 3 else SLASSConfig.paper(3, num_robot_particles=60, num_source_particles=60)
    env = SLASSEnv(config=policy.episode_config(config))
    obs, _ = env.reset(seed=seed)
    policy.reset(env.config, seed=seed)
    for _ in range(cycles):
        d = Decision.from_env(env, obs)
        a = policy.act(d)
        yield d, a
        obs, _, term, trunc, _ = env.step(a.ravel())
        if term or trunc:
            return


def assert_same_episodes(fast, generic, k: int, seed: int):
    """``fast`` (on its constant kernels) and ``generic`` make the same decisions bit for bit
    over a whole seeded episode, with the same trial identity; the last decision."""
    assert fast._constants is not None and fast.describe() == generic.describe()  # the same trials
    steps = 0
    for (d, a), (_, b) in zip(_episode(fast, k, seed=seed), _episode(generic, k, seed=seed)):
        assert np.array_equal(a, b) and fast.last_feasible == generic.last_feasible, d.cycle
        steps += 1
    assert fast._plan.kernel is fast._constants and steps > 20
    return d


@pytest.mark.parametrize("k", [1, 2, 3])
def test_the_shipped_agents_episodes_are_the_generic_kernels_bit_for_bit(k):
    """Whole episodes, the K = 3 agent's approach slots and the projection included: the
    agent on its constant kernels makes the decisions of the same agent on the generic kernel."""
    from policies import make

    fast, generic = make("learned", num_robots=k), make("learned", num_robots=k, kernel="generic")
    d = assert_same_episodes(fast, generic, k, seed=3)
    assert generic._plan.kernel is central_decision
    stopped = replace(d, stopped=np.ones(k, bool))  # every robot stopped: every row zero
    assert np.array_equal(fast.act(stopped), np.zeros((k, 2)))


@pytest.mark.parametrize("k", [1, 3])
def test_the_any_k_agents_episodes_are_the_generic_kernels_bit_for_bit(k):
    from policies import make

    options = {"model": "dagger_shared", "project": True, "separation_margin": 1.0, "approach": True}
    fast, generic = make("sb3", **options), make("sb3", **options, kernel="generic")
    assert_same_episodes(fast, generic, k, seed=2)
    assert generic._plan.kernel is shared_decision


def test_observations_of_any_layout_give_the_same_action_and_bad_ones_an_error():
    """The K = 1 agent calls its compiled ``directions`` directly, typed for any strides and
    alignment: strided, unaligned and read-only observations give the same action; others
    are converted first."""
    from policies import make

    policy = make("learned", num_robots=1)
    d, expected = next(_episode(policy, 1, seed=0))
    x = d.observation
    strided = np.repeat(x, 2)[::2]
    buffer = np.zeros(x.nbytes + 1, np.uint8)
    unaligned = np.frombuffer(buffer.data, dtype=np.float32, count=x.size, offset=1)
    unaligned[:] = x  # numpy writes it element by element
    readonly = x.copy()
    readonly.flags.writeable = False
    assert not strided.flags.c_contiguous and not unaligned.flags.aligned
    for obs in (strided, unaligned, readonly, x.astype(np.float64), x.tolist()):
        np.testing.assert_array_equal(policy.act(replace(d, observation=obs)), expected)
    with pytest.raises(ValueError, match="observation's length"):
        policy.act(replace(d, observation=x[:-1]))
    np.testing.assert_array_equal(policy.act(d), expected)  # and it goes on


def test_the_any_k_agent_at_k_1_refuses_a_decision_of_another_team_size():
    from policies import make

    policy = make("sb3", model="dagger_shared")
    d, _ = next(_episode(policy, 1, seed=0))
    with pytest.raises(ValueError, match="agent_observations must be one per robot"):
        policy.act(replace(d, agent_observations=d.agent_observations * 2))


def test_a_policy_pickles_after_it_has_decided():
    from policies import make

    policy = make("learned", num_robots=2)
    decisions = [d for d, _ in _episode(policy, 2, seed=1, cycles=3)]
    assert policy._plan is not None
    again = pickle.loads(pickle.dumps(policy))
    assert again._plan is None  # a cache, planned again at its next decision
    fresh = make("learned", num_robots=2)
    for d in decisions:
        np.testing.assert_array_equal(again.act(d), fresh.act(d))


def test_a_policy_pickled_to_another_process_loads_its_kernels_from_numbas_cache(tmp_path):
    """The constant kernels are rebuilt on loading (a pickled numba kernel would compile
    again there, without a cache), so the other process loads them from the cache."""
    import subprocess
    import sys

    from policies import make

    policy = make("learned", num_robots=1)
    d, expected = next(_episode(policy, 1, seed=5))
    assert policy._constants.ready(("direct",))  # compiled, so in the cache
    (tmp_path / "policy.pkl").write_bytes(pickle.dumps((policy, d)))
    script = (
        "import pickle, sys; import numpy as np\n"
        "policy, d = pickle.loads(open(sys.argv[1], 'rb').read())\n"
        "a = policy.act(d)\n"
        "k = policy._constants.directions\n"
        "print(a.tobytes().hex(), sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values()))\n"
    )
    run = subprocess.run([sys.executable, "-c", script, str(tmp_path / "policy.pkl")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    action, hits, misses = run.stdout.split()
    assert bytes.fromhex(action) == expected.tobytes() and (int(hits), int(misses)) == (1, 0)
