"""Robustness: bad input, numerical faults, determinism and long runs, in one place.

The issue "Robustness: bad input, numerical faults, determinism, and long runs" item by item:

1. Bad input gets a clear error that names what is wrong, and changes nothing
   (:func:`test_bad_gym_action_named_and_nothing_changes`, ... ``test_sb3_*``; the CLI in
   ``tests/test_cli.py``). Other test files go deeper on single items; the sweeps here hit
   every item of the issue's list once, asserting the message and the unchanged state.
2. Numerical faults: the filters never produce NaN or inf (Hypothesis over adversarial
   range sequences), and recover by their documented strategy (log-domain weights, the
   physical outlier gate, weight resets), reported in ``info["filter"]`` of both envs.
3. Determinism: same seed, bit-identical episodes in-process, in another process (with
   another ``PYTHONHASHSEED``), after pickling mid-episode and continuing in the other
   process, and for the scripted policies through :func:`policies.run_episode`.
4. Long runs: no memory growth (a tracemalloc check of the Python heap; 2e4 steps of the
   C heap, glibc's own count, in a fresh process behind ``@pytest.mark.slow``; 1e5 steps
   in ``slass_lab/benchmarks/bench_memory.py``).

Small particle counts keep the file fast (about 30 s on one core).
"""

from __future__ import annotations

import copy
import ctypes
import gc
import hashlib
import json
import os
import pickle
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import policies
from slass_env import RBPF, SLASSConfig, TwoStageFilter
from slass_env.envs.gym_env import SLASSEnv
from slass_env.envs.pz_env import SLASSParallelEnv
from slass_env.model import (
    RangeModel,
    distances,
    unit_controls,
)

REPO = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve()
PY = sys.executable
SMALL = {"num_robot_particles": 12, "num_source_particles": 12}
FILTERS = [RBPF, TwoStageFilter]


def cfg(k=2, **kw) -> SLASSConfig:
    return SLASSConfig(num_robots=k, **{**SMALL, **kw})


def gym_env(k=2, **kw) -> SLASSEnv:
    return SLASSEnv(config=cfg(k, **kw))


def par_env(k=2, reward_sharing="team", **kw) -> SLASSParallelEnv:
    return SLASSParallelEnv(config=cfg(k, **kw), reward_sharing=reward_sharing)


# ============================================================================ helpers
def digest(obj, h=None) -> str:
    """A SHA-256 of nested step outputs, exact to the bit (array bytes, float.hex)."""
    top = h is None
    h = hashlib.sha256() if top else h
    if isinstance(obj, dict):
        h.update(b"{")
        for key in sorted(obj, key=str):
            h.update(repr(key).encode())
            digest(obj[key], h)
        h.update(b"}")
    elif isinstance(obj, np.ndarray):
        h.update(f"nd{obj.dtype.str}{obj.shape}".encode())
        h.update(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, (list, tuple)):
        h.update(f"[{len(obj)}".encode())
        for x in obj:
            digest(x, h)
    elif isinstance(obj, (bool, np.bool_)):
        h.update(b"T" if obj else b"F")
    elif isinstance(obj, (float, np.floating)):
        h.update(float(obj).hex().encode())
    elif isinstance(obj, (int, np.integer)):
        h.update(f"i{int(obj)}".encode())
    elif obj is None or isinstance(obj, str):
        h.update(repr(obj).encode())
    else:
        raise TypeError(f"digest: unsupported {type(obj)}")
    return h.hexdigest() if top else ""


def core_state(core) -> dict:
    """Every piece of mutable state of an env's core: truth, belief, generators, views."""
    w, b = core.world, core.belief
    return {
        "true_robots": w.robot_positions.copy(),
        "stopped": w.stopped.copy(),
        "cycle": w.cycle,
        "source": w.source_position.copy(),
        "meas_rng": copy.deepcopy(w.measurement_rng.bit_generator.state),
        "motion_rng": copy.deepcopy(w.motion_rng.bit_generator.state),
        "filter_rng": copy.deepcopy(b.rng.bit_generator.state),
        "robot_particles": np.array(b.robot_particles),
        "source_particles": np.array(b.source_particles),
        "log_robot_weights": b.log_robot_weights.copy(),
        "log_source_weights": b.log_source_weights.copy(),
        "health": b.health.as_dict(),
        "source_ranges": np.array(core.source_ranges),
        "robot_ranges": np.array(core.robot_ranges),
        "trails": len(core.trails),
        "violations": core.violations_total,
        "obs": core.centralised_observation(),
        "agent_obs": core.agent_observations(),
    }


def filter_state(f) -> dict:
    return {
        "robot_particles": np.array(f.robot_particles),
        "source_particles": np.array(f.source_particles),
        "lrw": f.log_robot_weights.copy(),
        "lsw": f.log_source_weights.copy(),
        "rng": copy.deepcopy(f.rng.bit_generator.state),
        "health": f.health.as_dict(),
    }


def assert_healthy(f) -> None:
    """No NaN/inf anywhere in a belief; weights normalised; estimates finite."""
    assert np.all(np.isfinite(f.robot_particles)) and np.all(np.isfinite(f.source_particles))
    for lw, axis in ((f.log_robot_weights, None), (f.log_source_weights, -1)):
        assert not np.any(np.isnan(lw)) and not np.any(np.isposinf(lw))
        np.testing.assert_allclose(np.exp(lw).sum(axis=axis), 1.0, rtol=0, atol=1e-9)
    for mean, cov in (f.robot_estimate(), f.source_estimate()):
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    assert 1.0 - 1e-9 <= f.robot_ess() <= f.num_robot_particles + 1e-9
    assert np.all(np.isfinite(f.source_ess()))


def assert_in_space(obs, space) -> None:
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs)), obs
    assert space.contains(obs), (obs, space)


def random_pz_actions(env, rng) -> dict:
    return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}


# ============================================================================ 1. bad input
BAD_GYM_ACTIONS = {  # name: (action for K robots, what the message must say)
    "nan": (lambda k: np.r_[np.nan, np.zeros(2 * k - 1)].astype(np.float32), r"action.*finite"),
    "inf": (lambda k: np.r_[np.zeros(2 * k - 1), np.inf], r"action.*finite"),
    "-inf": (lambda k: np.full(2 * k, -np.inf), r"action.*finite"),
    "too_short": (lambda k: np.zeros(2 * k - 1, np.float32), r"action.*shape"),
    "too_long": (lambda k: np.zeros(2 * k + 2, np.float32), r"action.*shape"),
    "k_by_2": (lambda k: np.zeros((k, 2), np.float32), r"action.*shape"),
    "str_dtype": (lambda k: np.array(["0.1"] * (2 * k)), r"action.*dtype"),
    "object_dtype": (lambda k: np.array([None] * (2 * k), dtype=object), r"action.*dtype"),
    "complex_dtype": (lambda k: np.ones(2 * k, dtype=np.complex64), r"action.*dtype"),
}


@pytest.mark.parametrize("bad", sorted(BAD_GYM_ACTIONS))
def test_bad_gym_action_named_and_nothing_changes(bad):
    make_bad, message = BAD_GYM_ACTIONS[bad]
    k = 2
    env = gym_env(k, belief="two_stage" if bad.startswith("-") else "rbpf")
    env.reset(seed=5)
    env.step(np.array([1.0, 0.0, 0.0, 1.0], np.float32))
    before = core_state(env.core)
    with pytest.raises(ValueError, match=message):
        env.step(make_bad(k))
    assert digest(core_state(env.core)) == digest(before)
    obs, *_ = env.step(np.array([1.0, 0.0, 0.0, 1.0], np.float32))  # still usable
    assert_in_space(obs, env.observation_space)


def _bad_pz(k):
    ok = {f"robot_{i}": np.zeros(2, np.float32) for i in range(k)}
    return {
        "nan": ({**ok, "robot_1": np.array([np.nan, 0.0], np.float32)}, r"robot_1.*finite"),
        "inf": ({**ok, "robot_1": np.array([0.0, np.inf])}, r"robot_1.*finite"),
        "wrong_shape": ({**ok, "robot_1": np.zeros(4, np.float32)}, r"robot_1.*shape"),
        "scalar": ({**ok, "robot_0": 0.5}, r"robot_0.*shape"),
        "str_dtype": ({**ok, "robot_1": np.array(["a", "b"])}, r"robot_1.*dtype"),
        "unknown_agent": ({**ok, "robot_7": np.zeros(2, np.float32)}, r"unknown agent.*robot_7"),
        "unknown_agent_int_key": ({**ok, 0: np.zeros(2, np.float32)}, r"unknown agent.*0"),
        "not_a_dict": (np.zeros((k, 2), np.float32), r"actions must be a dict"),
    }


@pytest.mark.parametrize("bad", sorted(_bad_pz(3)))
def test_bad_parallel_action_named_and_nothing_changes(bad):
    actions, message = _bad_pz(3)[bad]
    env = par_env(3)
    env.reset(seed=6)
    rng = np.random.default_rng(0)
    env.step(random_pz_actions(env, rng))
    before, agents = core_state(env.core), list(env.agents)
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    assert digest(core_state(env.core)) == digest(before)
    assert env.agents == agents
    obs, *_ = env.step(random_pz_actions(env, rng))
    for a, o in obs.items():
        assert_in_space(o, env.observation_space(a))


INVALID_CONFIGS = [  # (fields, the name the message must contain)
    ({"num_robot_particles": 0}, "num_robot_particles"),
    ({"num_robot_particles": -3}, "num_robot_particles"),
    ({"num_source_particles": 0}, "num_source_particles"),
    ({"num_source_particles": -1}, "num_source_particles"),
    ({"num_robot_particles": 2.5}, "num_robot_particles"),
    ({"num_robots": 0}, "num_robots"),
    ({"num_robots": -2}, "num_robots"),
    ({"d_min": -1.0}, "d_min"),
    ({"d_min": float("nan")}, "d_min"),
    ({"step_length": 0.0}, "step_length"),
    ({"step_length": -1.0}, "step_length"),
    ({"step_length": float("inf")}, "step_length"),
    ({"sigma_z2": 0.0}, "sigma_z2"),
    ({"sigma_c2": -0.1}, "sigma_c2"),
    ({"alpha": 0.0}, "alpha"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"stop_radius": -5.0}, "stop_radius"),
    ({"belief": "kalman"}, "belief"),
    ({"robot_starts": ((0.0, 0.0), (0.0, 0.0))}, "robot_starts"),  # on each other
    ({"num_robots": 3, "robot_starts": ((0.0, 0.0), (5.0, 0.0), (5.0, 0.0))}, "robot_starts"),
    ({"robot_starts": ((100.0, 100.0), (0.0, 0.0))}, "robot_starts"),  # on the source
    ({"robot_starts": ((100.0, 100.0), (0.0, 0.0)), "stop_radius": 0.0}, "robot_starts"),
    ({"robot_starts": ((0.0, 0.0),)}, "robot_starts"),  # wrong count
    ({"robot_starts": ((0.0, float("nan")), (5.0, 0.0))}, "robot_starts"),
    ({"area": (0.0, 0.0, 0.0, 150.0)}, "area"),  # empty
    ({"area": (0.0, 0.0, 150.0, 0.0)}, "area"),
    ({"area": (10.0, 10.0, 10.0, 10.0)}, "area"),
    ({"area": (150.0, 150.0, 0.0, 0.0)}, "area"),  # inverted
    ({"area": (0.0, 0.0, 150.0)}, "area"),
    ({"area": (0.0, 0.0, float("inf"), 150.0)}, "area"),
    ({"source_position": (200.0, 100.0)}, "source_position"),
    ({"source_position": (float("nan"), 100.0)}, "source_position"),
]


@pytest.mark.parametrize("fields, name", INVALID_CONFIGS, ids=[repr(f)[:60] for f, _ in INVALID_CONFIGS])
def test_invalid_configuration_names_the_field_in_config_and_both_envs(fields, name):
    for build in (lambda: SLASSConfig(**fields), lambda: SLASSEnv(**fields), lambda: SLASSParallelEnv(**fields)):
        with pytest.raises(ValueError, match=name):
            build()


def test_invalid_replace_leaves_the_config_unchanged():
    c = cfg(2)
    with pytest.raises(ValueError, match="num_robot_particles"):
        c.replace(num_robot_particles=0)
    assert c.num_robot_particles == 12 and c == cfg(2)


BAD_RANGES = [  # (source_ranges, robot_ranges, name in the message) for K = 2
    ([np.nan, 50.0], [5.0], "source_ranges"),
    ([50.0, np.inf], [5.0], "source_ranges"),
    ([50.0, 50.0], [-np.inf], "robot_ranges"),
    ([50.0, 50.0], [np.nan], "robot_ranges"),
    ([50.0], [5.0], "source_ranges"),
    ([50.0, 50.0, 50.0], [5.0], "source_ranges"),
    ([[50.0, 50.0]], [5.0], "source_ranges"),
    ([50.0, 50.0], [5.0, 5.0], "robot_ranges"),
    ([50.0, 50.0], None, "robot_ranges"),
    ([50.0, 50.0], 5.0, "robot_ranges"),
    (["50", "50"], [5.0], "source_ranges"),
    ([50.0, 50.0], np.array([None], dtype=object), "robot_ranges"),
    (np.array([50, 50], dtype=complex), [5.0], "source_ranges"),
]


@pytest.mark.parametrize("cls", FILTERS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("src, rr, name", BAD_RANGES, ids=[f"{i}-{n}" for i, (_, _, n) in enumerate(BAD_RANGES)])
def test_standalone_filter_rejects_bad_ranges_naming_them_state_unchanged(cls, src, rr, name):
    f = cls(cfg(2), rng=3)
    f.update([99.0, 96.0], [5.0])
    f.predict([[1.0, 0.0], [0.0, 1.0]])
    before = filter_state(f)
    with pytest.raises(ValueError, match=name):
        f.update(src, rr)
    assert digest(filter_state(f)) == digest(before)
    assert_healthy(f)


@pytest.mark.parametrize("cls", FILTERS, ids=lambda c: c.__name__)
@pytest.mark.parametrize(
    "controls",
    [
        [[np.nan, 0.0], [0.0, 1.0]],
        [[1.0, 0.0]],
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        [["a", "b"], ["c", "d"]],
        [[np.inf, 0.0], [0.0, 0.0]],
    ],
    ids=["nan", "short", "wide", "str", "inf"],
)
def test_standalone_filter_rejects_bad_controls_naming_them_state_unchanged(cls, controls):
    f = cls(cfg(2), rng=3)
    f.update([99.0, 96.0], [5.0])
    before = filter_state(f)
    with pytest.raises(ValueError, match="controls"):
        f.predict(controls)
    assert digest(filter_state(f)) == digest(before)


@pytest.mark.parametrize("cls", FILTERS, ids=lambda c: c.__name__)
def test_negative_ranges_are_accepted_and_handled(cls):
    """Near r = 0 the Gaussian model (eq. 1) gives negative ranges: accepted, used, not gated."""
    c = cfg(2, robot_starts=((0.5, 0.0), (0.0, 6.0)), source_position=(0.0, 0.0), stop_radius=0.1)
    f = cls(c, rng=0)
    for z in (-0.05, -0.2, -0.0, -0.3):
        f.update([z, 6.0], [6.0])
        assert_healthy(f)
    assert f.health.gated_ranges == 0 and f.health.weight_resets == 0
    f.update([-1e-300, 6.0], [6.0])  # a subnormal-ish negative
    assert_healthy(f)


def test_unknown_policy_names_are_value_errors_listing_the_known():
    for name in ("nope", "MI", "sb3 ", "", "two_stage"):
        with pytest.raises(ValueError, match=r"unknown policy .*available") as e:
            policies.make(name)
        assert repr(name) in str(e.value)
        for known in policies.available():
            assert known in str(e.value)
    with pytest.raises(ValueError, match="iterations|bad options"):
        policies.make("mi", iterations=-1)
    with pytest.raises(ValueError, match="nonsense"):
        policies.make("flocking", nonsense=1)


def test_sb3_missing_model_file_names_the_path(tmp_path):
    missing = tmp_path / "no_such_model.zip"
    with pytest.raises((FileNotFoundError, ValueError), match="no_such_model"):
        policies.make("sb3", model=str(missing))
    with pytest.raises((FileNotFoundError, ValueError), match="not_shipped_at_all"):
        policies.make("sb3", model="not_shipped_at_all")
    with pytest.raises(ValueError, match="path"):
        policies.make("sb3")  # no path at all


@pytest.mark.parametrize("trust", [False, True])
@pytest.mark.parametrize(
    "kind", ["random_bytes", "empty", "zip_without_data", "zip_with_garbage_data", "truncated_zip"]
)
def test_sb3_corrupt_model_file_is_a_value_error_naming_the_path(tmp_path, kind, trust):
    """Refused unread without ``trust`` (a zip unpickles code); with it, corrupt is a ValueError too."""
    path = tmp_path / f"corrupt_{kind}.zip"
    rng = np.random.default_rng(0)
    if kind == "random_bytes":
        path.write_bytes(rng.bytes(4096))
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "zip_without_data":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("readme.txt", "not a model")
    elif kind == "zip_with_garbage_data":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("data", json.dumps({"policy_class": {"__module__": "x.ppo.y"}}))
            zf.writestr("policy.pth", rng.bytes(100))
    else:
        with zipfile.ZipFile(tmp_path / "whole.zip", "w") as zf:
            zf.writestr("data", "{}" * 500)
        path.write_bytes((tmp_path / "whole.zip").read_bytes()[:300])
    with pytest.raises(ValueError, match=f"corrupt_{kind}"):
        policies.make("sb3", model=str(path), trust=trust)


@pytest.mark.parametrize("kind", ["random_bytes", "empty", "truncated", "pickle_of_an_object"])
def test_sb3_corrupt_safe_weights_are_a_value_error_naming_the_path(tmp_path, kind):
    """A ``.pt`` agent whose JSON records its hash but whose bytes are no tensor state dict."""
    sb3 = pytest.importorskip("stable_baselines3")
    from policies.learned.format import save_agent

    model = sb3.PPO("MlpPolicy", SLASSEnv(config=cfg(2)), n_steps=64, device="cpu", policy_kwargs={"net_arch": [8]})
    good = save_agent(model, tmp_path / "g.pt")
    path = tmp_path / f"corrupt_{kind}.pt"
    data = {"random_bytes": np.random.default_rng(0).bytes(4096), "empty": b"", "truncated": good.read_bytes()[:300]}
    data["pickle_of_an_object"] = pickle.dumps({"w": {"a": 1}}, protocol=2)
    path.write_bytes(data[kind])
    meta = json.loads(good.with_suffix(".json").read_text())
    meta["agent"]["weights_sha256"] = hashlib.sha256(data[kind]).hexdigest()
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=f"corrupt_{kind}"):
        policies.make("sb3", model=str(path))


def test_sb3_corrupt_metadata_json_is_a_value_error_naming_it(tmp_path):
    path = tmp_path / "model_meta.pt"
    path.write_bytes(b"PK")
    path.with_suffix(".json").write_text("{not json")
    with pytest.raises(ValueError, match=r"model_meta\.json"):
        policies.make("sb3", model=str(path))


# ============================================================================ 2. numerical faults
# ranges that are legitimate, extreme or nonsense but finite: none may break the filter
EXTREME = [0.0, -0.0, 1e4, -1e4, 1e300, -1e300, 5e-324, -5e-324, 1e-300, 212.132, 1e8, -3.0]
range_value = st.one_of(st.floats(-5.0, 260.0), st.sampled_from(EXTREME))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    k=st.integers(1, 3),
    cls=st.sampled_from(FILTERS),
    thr=st.sampled_from([1.0, 0.5, 0.0]),
    seed=st.integers(0, 2**16),
    data=st.data(),
)
def test_filters_never_produce_nan_or_inf_on_adversarial_ranges(k, cls, thr, seed, data):
    p = k * (k - 1) // 2
    f = cls(SLASSConfig(num_robots=k, num_robot_particles=6, num_source_particles=5, resample_threshold=thr), rng=seed)
    n_cycles = data.draw(st.integers(1, 6), label="cycles")
    for _ in range(n_cycles):
        z_src = data.draw(hnp.arrays(np.float64, k, elements=range_value), label="z_src")
        z_rr = data.draw(hnp.arrays(np.float64, p, elements=range_value), label="z_rr")
        gated_before = f.health.gated_ranges
        f.update(z_src, z_rr)
        assert_healthy(f)
        assert f.health.gated_ranges - gated_before == len(f.health.last_gated) <= k + p
        # a range beyond any physical distance in the area (and its belief) is always gated
        assert all(f"source[{i}]" in f.health.last_gated for i in range(k) if abs(z_src[i]) >= 1e4)
        assert all(f"robot[{i}]" in f.health.last_gated for i in range(p) if abs(z_rr[i]) >= 1e4)
        controls = data.draw(hnp.arrays(np.float64, (k, 2), elements=st.floats(-1.0, 1.0)), label="controls")
        f.predict(controls)
        assert_healthy(f)


@pytest.mark.parametrize("cls", FILTERS, ids=lambda c: c.__name__)
def test_every_weight_underflowing_at_once_is_exact_in_log_domain(cls):
    """A pair range that every robot particle explains with likelihood e^(-1e5) (0 in
    linear scale), yet physically possible: no reset, no gate, weights valid and finite."""
    f = cls(cfg(2, resample_threshold=0.0), rng=1)
    for _ in range(3):
        f.predict([[1.0, 0.0], [0.0, 1.0]])
        f.update([137.0, 136.0], [7.0])
    rp = np.array(f.robot_particles)
    z_rr = distances(rp[:, 0], rp[:, 1]).max() + f.config.area_diagonal + 10.0
    ll = RangeModel(0.0, 1.0, 0.1, 0.01).log_likelihood(z_rr, distances(rp[:, 0], rp[:, 1]))
    assert np.exp(ll).max() == 0.0  # the premise
    f.update([137.0, 136.0], [z_rr])
    assert f.health.gated_ranges == 0 and f.health.weight_resets == 0
    assert_healthy(f)


def _inject_measurements(monkeypatch, env, faults: dict):
    """Make ``env``'s measurements faulty on the cycles in ``faults`` (cycle -> function(z_src,
    z_rr) -> (z_src, z_rr)), through the public seam every env measures by: its batched
    world's ``measure`` (``env.core.batch.world``). The true draw happens anyway, so the
    world's random streams are those of an unpatched twin."""
    batch, world = env.core.batch.world, env.core.world
    real = batch.measure

    def measure(envs=None):
        z_src, z_rr = real(envs)
        fault = faults.get(world.cycle)
        return fault(z_src[0].copy(), z_rr[0].copy()) if fault else (z_src[0], z_rr[0])

    monkeypatch.setattr(batch, "measure", lambda envs=None: tuple(z[None] for z in measure(envs)))


def _set(arr, i, v):
    arr[i] = v
    return arr


@pytest.mark.parametrize("estimator", ["rbpf", "two_stage"])
def test_gym_env_outlier_range_is_gated_reported_and_harmless(monkeypatch, estimator):
    env, twin = gym_env(2, belief=estimator), gym_env(2, belief=estimator)
    _, info0 = env.reset(seed=11)
    twin.reset(seed=11)
    _inject_measurements(
        monkeypatch,
        env,
        {
            3: lambda s, r: (_set(s, 0, 1e4), r),  # a source range outlier
            5: lambda s, r: (s, _set(r, 0, 1e4)),  # a robot range outlier
            7: lambda s, r: (np.full_like(s, -1e4), np.full_like(r, 1e8)),  # every range at once
        },
    )
    assert info0["filter_gated_ranges"] == 0
    expected_gated = {3: ["source[0]"], 5: ["robot[0]"], 7: ["source[0]", "source[1]", "robot[0]"]}
    a = np.array([1.0, 0.2, 0.2, 1.0], np.float32)
    total = 0
    for cycle in range(1, 10):
        obs, r, _term, _trunc, info = env.step(a)
        _, r_twin, *_ = twin.step(a)
        assert_in_space(obs, env.observation_space)
        assert np.isfinite(r)
        last = expected_gated.get(cycle, [])
        total += len(last)
        assert env.belief.health.last_gated == last, cycle  # the full record, names and all
        source_flags = [f"source[{k}]" in last for k in range(2)]
        np.testing.assert_array_equal(info["filter_gated_source"], source_flags)  # the info's fixed-shape form
        np.testing.assert_array_equal(info["filter_gated_robot"], [int("robot[0]" in last)] * 2)
        assert info["filter_gated_ranges"] == total, cycle
        assert info["filter_weight_resets"] == 0
        assert np.isfinite(info["source_error"]) and np.all(np.isfinite(info["robot_errors"]))
        # the truth (and the reward, from the truth) does not depend on a bad reading
        np.testing.assert_array_equal(env.true_robot_positions, twin.true_robot_positions)
        assert r == r_twin
    assert_healthy(env.belief)


def test_parallel_env_outlier_and_zero_range_reported_per_agent(monkeypatch):
    env = par_env(3)
    env.reset(seed=12)
    _inject_measurements(
        monkeypatch,
        env,
        {
            2: lambda s, r: (_set(s, 2, 1e4), r),
            4: lambda s, r: (_set(s, 1, 0.0), r),  # robot 1 "on the source" though it is not
            5: lambda s, r: (_set(s, 1, -0.2), r),  # and a negative reading
        },
    )
    rng = np.random.default_rng(1)
    for cycle in range(1, 8):
        obs, rew, _term, _trunc, infos = env.step(random_pz_actions(env, rng))
        for agent in env.possible_agents:
            assert_in_space(obs[agent], env.observation_space(agent))
            assert np.isfinite(rew[agent])
            f = infos[agent]
            assert f["filter_gated_ranges"] == (0 if cycle < 2 else 1)
            np.testing.assert_array_equal(f["filter_gated_source"], [False, False, cycle == 2])
            assert not f["filter_gated_robot"].any()
            assert f["filter_weight_resets"] == 0
        assert env.belief.health.last_gated == (["source[2]"] if cycle == 2 else [])
    assert_healthy(env.belief)


@pytest.mark.parametrize("env_kind", ["gym", "parallel"])
def test_env_every_weight_underflowing_at_once(monkeypatch, env_kind):
    env = gym_env(2) if env_kind == "gym" else par_env(2)
    env.reset(seed=13)

    def far_pair(s, r):
        rp = np.array(env.belief.robot_particles)
        z = distances(rp[:, 0], rp[:, 1]).max() + env.config.area_diagonal + 10.0
        ll = RangeModel(0.0, 1.0, 0.1, 0.01).log_likelihood(z, distances(rp[:, 0], rp[:, 1]))
        assert np.exp(ll).max() == 0.0  # the premise: every robot particle underflows
        return s, np.array([z])

    _inject_measurements(monkeypatch, env, {4: far_pair})
    for _ in range(6):
        if env_kind == "gym":
            obs, _r, *_, info = env.step(np.array([1.0, 0.0, 0.0, 1.0], np.float32))
            assert_in_space(obs, env.observation_space)
        else:
            obs, _r, *_, infos = env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([0.0, 1.0])})
            info = infos["robot_0"]
            for a, o in obs.items():
                assert_in_space(o, env.observation_space(a))
        assert info["filter_gated_ranges"] == 0 and info["filter_weight_resets"] == 0
        assert_healthy(env.belief)


@pytest.mark.parametrize(
    "belief, module_name", [("rbpf", "slass_env.belief.rbpf"), ("two_stage", "slass_env.belief.two_stage")]
)
def test_env_reports_weight_reset_when_every_likelihood_is_nan(monkeypatch, belief, module_name):
    """Fault injection below the gate: the likelihood pass returns NaN for one cycle. The
    filter resets the level (documented), ``info["filter_weight_resets"]`` counts it, and
    the observation stays finite and in its space."""
    import importlib

    module = importlib.import_module(module_name)
    env = gym_env(2, belief=belief)
    env.reset(seed=14)
    a = np.array([1.0, 0.0, 0.0, 1.0], np.float32)
    env.step(a)
    real = module.pair_log_likelihood
    nan = lambda z, rp, pairs, keep, model, robust=None: np.full(rp.shape[0], np.nan)  # noqa: E731
    monkeypatch.setattr(module, "pair_log_likelihood", nan)
    obs, _r, *_, info = env.step(a)
    assert info["filter_weight_resets"] >= 1
    assert_in_space(obs, env.observation_space)
    assert_healthy(env.belief)
    monkeypatch.setattr(module, "pair_log_likelihood", real)
    resets = info["filter_weight_resets"]
    for _ in range(3):
        obs, _r, *_, info = env.step(a)
        assert_in_space(obs, env.observation_space)
    assert info["filter_weight_resets"] == resets  # recovered: no further resets


@pytest.mark.parametrize("cls", FILTERS, ids=lambda c: c.__name__)
def test_robot_exactly_on_the_source_through_the_env(cls):
    """stop_radius = 0, no control error: robot 0 drives exactly onto the source (r = 0,
    ranges around 0, half of them negative) while robot 1 keeps moving."""
    estimator = "rbpf" if cls is RBPF else "two_stage"
    env = gym_env(
        2,
        robot_starts=((3.0, 0.0), (0.0, 20.0)),
        source_position=(0.0, 0.0),
        stop_radius=0.0,
        sigma_c2=0.0,
        belief=estimator,
    )
    env.reset(seed=15)
    for _ in range(3):
        obs, _r, _term, _trunc, info = env.step(np.array([-1.0, 0.0, 0.0, 1.0], np.float32))
    assert info["distances"][0] == 0.0 and env.stopped[0]
    saw_negative = False
    for _ in range(30):
        obs, r, _term, _trunc, info = env.step(np.array([0.0, 0.0, 1.0, 0.0], np.float32))
        saw_negative |= env.core.source_ranges[0] < 0
        assert_in_space(obs, env.observation_space)
        assert np.isfinite(r)
        assert info["filter_weight_resets"] == 0
        assert_healthy(env.belief)
    assert saw_negative  # the premise: negative ranges went through the filter


def test_huge_finite_action_is_still_a_direction():
    """Finite actions are directions whatever their norm (scaled actions give the same
    trajectory): an action of norm 1e200 must move the robot like the unit action. At
    present ``unit_controls`` squares the entries and overflows to inf, turning the
    direction into 'stay'."""
    np.testing.assert_allclose(unit_controls(np.array([[1e200, 0.0], [0.0, -1e300]]), 1.0), [[1.0, 0.0], [0.0, -1.0]])
    env_a, env_b = gym_env(2, sigma_c2=0.0), gym_env(2, sigma_c2=0.0)
    env_a.reset(seed=16)
    env_b.reset(seed=16)
    oa, ra, *_ = env_a.step(np.array([1.0, 0.0, 0.0, 1.0]))
    ob, rb, *_ = env_b.step(np.array([1e200, 0.0, 0.0, 1e250]))
    np.testing.assert_array_equal(env_a.true_robot_positions, env_b.true_robot_positions)
    assert np.array_equal(oa, ob) and ra == rb


@pytest.mark.parametrize("cls", FILTERS, ids=lambda c: c.__name__)
def test_extreme_finite_ranges_raise_no_floating_point_warnings(cls):
    """Gating a range of 1e300 m must not overflow: under ``-W error`` (or
    ``np.seterr(over="raise")``) an overflow warning in the gate would crash the filter."""
    import warnings

    f = cls(cfg(2), rng=0)
    with warnings.catch_warnings(), np.errstate(over="raise", invalid="raise"):
        warnings.simplefilter("error")
        f.update([1e300, 99.0], [-1e300])
        f.update([-1.7e308, 1.7e308], [5.0])
    assert f.health.gated_ranges == 4
    assert_healthy(f)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    actions=hnp.arrays(
        np.float64,
        (8, 4),
        elements=st.one_of(st.floats(-1.0, 1.0), st.sampled_from([0.0, -0.0, 5e-324, 1e-9, -1e-9, 3.0e38, -2.0])),
    ),
)
def test_env_observations_stay_finite_and_in_space_for_any_bounded_action(seed, actions):
    env = gym_env(2, num_robot_particles=5, num_source_particles=5, max_cycles=6)
    obs, _ = env.reset(seed=seed)
    assert_in_space(obs, env.observation_space)
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        assert_in_space(obs, env.observation_space)
        assert np.isfinite(r) and np.all(np.isfinite(env.true_robot_positions))
        if term or trunc:
            obs, _ = env.reset()


# ============================================================================ 3. determinism
def gym_episode_digest(k: int, estimator: str, seed: int, steps: int = 40) -> str:
    """Seeded random actions through two episodes (a truncation, then a seedless reset)."""
    env = gym_env(k, belief=estimator, max_cycles=25)
    rng = np.random.default_rng(seed + 1)
    out = [env.reset(seed=seed)]
    for _ in range(steps):
        step = env.step(rng.uniform(-1, 1, 2 * k).astype(np.float32))
        out.append(step)
        if step[2] or step[3]:
            out.append(env.reset())
    return digest(out)


def parallel_episode_digest(k: int, seed: int, steps: int = 40) -> str:
    env = par_env(k, max_cycles=25, reward_sharing="individual")
    rng = np.random.default_rng(seed + 1)
    out = [env.reset(seed=seed)]
    for _ in range(steps):
        if not env.agents:
            out.append(env.reset())
        out.append(env.step(random_pz_actions(env, rng)))
    return digest(out)


def mid_episode_env(kind: str):
    """An env 5 cycles into a seeded episode (for pickling)."""
    rng = np.random.default_rng(7)
    if kind == "gym":
        env = gym_env(3, belief="two_stage", max_cycles=20)
        env.reset(seed=21)
        for _ in range(5):
            env.step(rng.uniform(-1, 1, 6).astype(np.float32))
    else:
        env = par_env(3, max_cycles=20)
        env.reset(seed=22)
        for _ in range(5):
            env.step(random_pz_actions(env, rng))
    return env


def continue_digest(env, kind: str, steps: int = 30) -> str:
    """Continue ``env`` with seeded actions, through the episode end and a seedless reset."""
    rng = np.random.default_rng(8)
    out = []
    for _ in range(steps):
        if kind == "gym":
            step = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            out.append(step)
            if step[2] or step[3]:
                out.append(env.reset())
        else:
            if not env.agents:
                out.append(env.reset())
            out.append(env.step(random_pz_actions(env, rng)))
    out.append(core_state(env.core))
    return digest(out)


def policy_config(name: str) -> SLASSConfig:
    if name == "mi":
        return SLASSConfig.paper(2, max_cycles=8)
    if name == "two-stage":  # its source filter holds M_r * M_s particles: keep them few
        return SLASSConfig.paper(2, max_cycles=8, num_robot_particles=30, num_source_particles=30)
    return SLASSConfig.paper(2, max_cycles=40)


def episode_record_digest(rec) -> str:
    return digest(
        [
            rec.true_positions,
            rec.estimated_positions,
            rec.source_estimates,
            rec.source_error,
            rec.distances,
            rec.min_separation,
            rec.planned_feasible,
            rec.rewards,
            rec.success,
            rec.cycles,
            rec.filter_health,
            rec.seed,
            rec.policy,
        ]
    )


def policy_digest(name: str, seed: int) -> str:
    return episode_record_digest(policies.run_episode(policy_config(name), policies.make(name), seed))


POLICY_CASES = [("mi", 3), ("two-stage", 3), ("flocking", 4), ("random", 5)]


def all_digests(pickle_dir: str | None = None) -> dict:
    """What the subprocess computes (also usable in-process)."""
    out = {
        "gym_k1_rbpf": gym_episode_digest(1, "rbpf", 101),
        "gym_k3_two_stage": gym_episode_digest(3, "two_stage", 102),
        "parallel_k3": parallel_episode_digest(3, 103),
    }
    for name, seed in POLICY_CASES:
        out[f"policy_{name}"] = policy_digest(name, seed)
    if pickle_dir is not None:
        for kind in ("gym", "parallel"):
            env = pickle.loads(Path(pickle_dir, f"{kind}.pkl").read_bytes())
            out[f"pickled_{kind}"] = continue_digest(env, kind)
    return out


def in_fresh_interpreter(function: str, *args: str, env: dict | None = None, timeout: float = 300):
    """``function(*args)`` of this very file, run in a fresh interpreter (``env``: variables
    added to this process's), its JSON result read back."""
    code = (
        "import importlib.util, json, sys\n"
        f"spec = importlib.util.spec_from_file_location('robustness_sub', {str(THIS)!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        f"print('RESULT=' + json.dumps(m.{function}(*{list(args)!r})))\n"
    )
    proc = subprocess.run(
        [PY, "-c", code], capture_output=True, text=True, check=False, timeout=timeout, cwd=str(REPO),
        env={**os.environ, **(env or {})},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT=")][-1]
    return json.loads(line[len("RESULT=") :])


@pytest.fixture(scope="module")
def other_process(tmp_path_factory):
    """Digests computed in a fresh interpreter with another PYTHONHASHSEED, from this very
    file; the pickles of mid-episode envs are made here and continued there."""
    d = tmp_path_factory.mktemp("pickles")
    originals = {}
    for kind in ("gym", "parallel"):
        env = mid_episode_env(kind)
        (d / f"{kind}.pkl").write_bytes(pickle.dumps(env))
        originals[kind] = env
    return in_fresh_interpreter("all_digests", str(d), env={"PYTHONHASHSEED": "4242"}, timeout=300), originals


@pytest.mark.parametrize(
    "key, compute",
    [
        ("gym_k1_rbpf", lambda: gym_episode_digest(1, "rbpf", 101)),
        ("gym_k3_two_stage", lambda: gym_episode_digest(3, "two_stage", 102)),
        ("parallel_k3", lambda: parallel_episode_digest(3, 103)),
    ],
    ids=["gym_k1_rbpf", "gym_k3_two_stage", "parallel_k3"],
)
def test_same_seed_bit_identical_in_process_and_across_processes(other_process, key, compute):
    first, second = compute(), compute()
    assert first == second, "two in-process runs differ"
    assert first == other_process[0][key], "the subprocess run differs"


def test_different_seeds_give_different_episodes():
    assert gym_episode_digest(2, "rbpf", 1, steps=5) != gym_episode_digest(2, "rbpf", 2, steps=5)
    assert parallel_episode_digest(2, 1, steps=5) != parallel_episode_digest(2, 2, steps=5)


@pytest.mark.parametrize("kind", ["gym", "parallel"])
def test_pickled_mid_episode_continues_identically_in_another_process(other_process, kind):
    digests, originals = other_process
    clone = pickle.loads(pickle.dumps(mid_episode_env(kind)))  # and an in-process copy
    original = originals[kind]
    d_orig = continue_digest(original, kind)
    assert d_orig == continue_digest(clone, kind)
    assert d_orig == digests[f"pickled_{kind}"]


@pytest.mark.parametrize("name, seed", POLICY_CASES, ids=[n for n, _ in POLICY_CASES])
def test_scripted_policy_episodes_identical_in_process_and_across_processes(other_process, name, seed):
    config = policy_config(name)
    a = policies.run_episode(config, policies.make(name), seed)
    b = policies.run_episode(config, policies.make(name), seed)
    for i, (x, y) in enumerate(zip(a.true_positions, b.true_positions, strict=True)):
        np.testing.assert_array_equal(x, y, err_msg=f"true positions, row {i}")
    assert episode_record_digest(a) == episode_record_digest(b)
    assert episode_record_digest(a) == other_process[0][f"policy_{name}"]


def test_reused_policy_and_env_do_not_leak_state_between_episodes():
    """One policy object and one env for several seeded episodes: each episode equals the
    one a fresh policy and a fresh env give."""
    from policies.rollout import make_env

    config = SLASSConfig(num_robots=2, num_robot_particles=20, num_source_particles=20, max_cycles=6)
    policy = policies.make("mi")
    fresh = {s: episode_record_digest(policies.run_episode(config, policies.make("mi"), s)) for s in (1, 2)}
    env = make_env(config, policy)
    reused = [episode_record_digest(policies.run_episode(config, policy, s, env=env)) for s in (2, 1, 2)]
    assert reused == [fresh[2], fresh[1], fresh[2]]


# ============================================================================ 4. long runs
def _random_steps(env, rng, n: int) -> None:
    for _ in range(n):
        *_, term, trunc, _info = env.step(rng.uniform(-1, 1, env.action_space.shape[0]).astype(np.float32))
        if term or trunc:
            env.reset()


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.slow
def test_no_memory_growth_quick():
    """3000 random steps of SLASS-v0 (K = 2, 8 x 8 particles, 100-cycle episodes): after an
    1800-step warm-up, the memory traced at episode boundaries over the last 800 steps
    does not grow (a leak of 40 bytes a step would show)."""
    env = gym_env(2, num_robot_particles=8, num_source_particles=8, max_cycles=100)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    _random_steps(env, rng, 1800)  # 18 episodes, untraced (tracemalloc is slow)
    gc.collect()
    tracemalloc.start()
    try:
        _random_steps(env, rng, 200)
        gc.collect()
        base = tracemalloc.get_traced_memory()[0]
        samples = []
        for _ in range(4):
            _random_steps(env, rng, 200)
            gc.collect()
            samples.append(tracemalloc.get_traced_memory()[0] - base)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # random headings never reach the source: every sample is at an episode boundary
    assert env.core.world.cycle % 100 == 0
    assert max(samples) < 32 * 1024, samples
    assert peak - base < 2 * 1024 * 1024, peak - base
    assert len(env.core.trails) <= 101  # the per-episode trail is bounded by the episode


class _MallInfo2(ctypes.Structure):
    """glibc's ``struct mallinfo2`` (``man 3 mallinfo2``)."""

    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost"
    )]  # fmt: skip


try:
    _LIBC = ctypes.CDLL(None)  # the process's own symbols: libc's among them
except OSError:  # pragma: no cover - not a POSIX process
    _LIBC = None
#: glibc >= 2.33 (Linux): the C heap can be counted
HAS_MALLINFO2 = _LIBC is not None and hasattr(_LIBC, "mallinfo2")
if HAS_MALLINFO2:
    _LIBC.mallinfo2.restype = _MallInfo2
    _LIBC.malloc.restype, _LIBC.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    _LIBC.free.argtypes = [ctypes.c_void_p]


def _malloc_bytes() -> int:
    """Bytes the C heap has handed out and not got back (glibc's ``mallinfo2``: in-use chunks
    plus mmapped ones, over every arena). numpy's array data and numba's runtime allocations
    come from it; Python's small objects do not (the tracemalloc test and the GC count
    cover those)."""
    info = _LIBC.mallinfo2()
    return info.uordblks + info.hblkhd


#: the C heap may grow by less than this over the 2e4 steps below: 6.5 bytes a step
HEAP_BOUND = 128 * 1024


@pytest.mark.skipif(not HAS_MALLINFO2, reason="needs glibc's mallinfo2 (Linux, glibc >= 2.33)")
def test_the_c_heap_count_sees_one_small_leak_a_step():
    """The instrument of the test below: 20,000 unfreed 1-byte ``malloc`` calls (one small
    leak a step for its 20,000 steps) count at least 24 bytes each, beyond its bound (the
    pointers' storage is made before the count starts)."""
    n = 20_000
    blocks = (ctypes.c_void_p * n)()
    before = _malloc_bytes()
    try:
        for i in range(n):
            blocks[i] = _LIBC.malloc(1)
        grown = _malloc_bytes() - before
    finally:
        for i in range(n):
            _LIBC.free(blocks[i])
    assert grown >= n * 24 > HEAP_BOUND, grown


def heap_growth() -> dict:
    """What :func:`test_no_native_memory_growth` checks, measured in the process that calls it:
    SLASS-v0 K = 2, 8 x 8 particles, a 3000-step warm-up, then 8 samples 2500 random steps
    apart of the C heap's and the resident set's growth (bytes; the heap's None without
    mallinfo2) and the GC objects' at the end."""
    env = gym_env(2, num_robot_particles=8, num_source_particles=8, max_cycles=500)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    _random_steps(env, rng, 3000)
    gc.collect()
    heap0 = _malloc_bytes() if HAS_MALLINFO2 else None
    rss0, objs0 = _rss_bytes(), len(gc.get_objects())
    heap, rss = [], []
    for _ in range(8):
        _random_steps(env, rng, 2500)
        gc.collect()
        heap.append(_malloc_bytes() - heap0 if HAS_MALLINFO2 else None)
        rss.append(_rss_bytes() - rss0)
    return {"heap": heap, "rss": rss, "objects": len(gc.get_objects()) - objs0}


@pytest.mark.slow
def test_no_native_memory_growth():
    """2e4 random steps (:func:`heap_growth`, in a fresh interpreter, so that no other test's
    allocations or allocator caches are in the count): the C heap (numpy's arrays, numba's
    runtime) grows by less than :data:`HEAP_BOUND` (one leaked allocation a step would
    show, however small, as would 6.5 bytes a step of growth; measured here: under 10 kB),
    the resident set by less than 5 MB (allocator noise), the Python objects not at all.
    About 30 s on one core."""
    growth = in_fresh_interpreter("heap_growth", timeout=600)
    assert max(growth["rss"]) < 5 * 2**20, [round(r / 2**20, 2) for r in growth["rss"]]
    assert growth["objects"] < 500, growth["objects"]
    if HAS_MALLINFO2:  # without glibc's count (not Linux / glibc) the RSS and GC checks above still hold
        assert max(growth["heap"]) < HEAP_BOUND, growth["heap"]
