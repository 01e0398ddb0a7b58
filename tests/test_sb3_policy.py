"""`policies.learned.policy.SB3Policy`: shipped models load and act, save-load round trips,
the NumPy forward pass matches SB3, bad models fail with clear errors, and model files
load without running their code (the safe format; legacy zips only with ``trust=True``)."""

from __future__ import annotations

import base64
import hashlib
import json
import pickle
import shutil
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from helpers import ARCHIVE, archived  # noqa: E402

from policies import make, run_episode  # noqa: E402
from policies.base import Decision  # noqa: E402
from policies.learned.convert import convert_zip  # noqa: E402
from policies.learned.format import save_agent  # noqa: E402
from policies.learned.names import MODELS_DIR, recommended_agent, resolve_model_path, shipped_models  # noqa: E402
from policies.learned.policy import SB3Policy  # noqa: E402
from slass_env.envs.gym_env import SLASSEnv  # noqa: E402
from slass_env.envs.pz_env import SLASSParallelEnv  # noqa: E402
from slass_env.model.config import SLASSConfig  # noqa: E402

TINY = SLASSConfig(num_robots=2, num_robot_particles=10, num_source_particles=10, max_cycles=30)

#: the shipped models and the K they were trained for (the any-K agent: test_learned_registry)
SHIPPED = {"mi_imitation_K1": 1, "mi_imitation_K2": 2, "ppo_campaign_K3": 3}

#: archived agents of every algorithm and route (agents/, not in the wheel) and their K
ARCHIVED = {"sac_K1": 1, "ppo_K2": 2, "sac_K2": 2, "ppo_K3": 3}


def shipped_name(k: int) -> str:
    return next(name for name, kk in SHIPPED.items() if kk == k)


def untrained(route: str, cfg: SLASSConfig, algo: str = "PPO", magnified: bool = False):
    import stable_baselines3 as sb3
    import torch

    torch.manual_seed(0)
    env = SLASSEnv(config=cfg) if route == "central" else _single_agent_env(cfg)
    cls = getattr(sb3, algo)
    kw = dict(net_arch=[16, 16])
    if magnified:
        from policies.learned.format import MagnifiedObs

        kw["features_extractor_class"] = MagnifiedObs
    return cls(
        "MlpPolicy",
        env,
        seed=0,
        device="cpu",
        policy_kwargs=kw,
        **({"learning_starts": 0, "buffer_size": 10} if algo == "SAC" else {"n_steps": 64}),
    )


def _single_agent_env(cfg):
    """A Gymnasium env with the per-robot spaces (enough to build a shared-route model)."""
    import gymnasium as gym

    par = SLASSParallelEnv(config=cfg)

    class One(gym.Env):
        observation_space = par.observation_space("robot_0")
        action_space = par.action_space("robot_0")

    return One()


def test_every_shipped_model_has_metadata():
    assert set(shipped_models()) == {*SHIPPED, "mi_imitation_any_K"}  # only the recommended agents ship
    for name, k in {**SHIPPED, **ARCHIVED}.items():
        meta = json.loads(((MODELS_DIR if name in SHIPPED else ARCHIVE) / f"{name}.json").read_text())
        for key in ("command", "total_timesteps", "wall_time_s", "libraries", "git_commit", "algorithm", "route"):
            assert meta.get(key) is not None, (name, key)
        assert meta["num_robots"] == k and meta["command"].startswith("slass train ")


@pytest.mark.parametrize("name", sorted({**SHIPPED, **ARCHIVED}))
def test_shipped_and_archived_models_load_and_finish_an_episode(name):
    k = {**SHIPPED, **ARCHIVED}[name]
    folder = MODELS_DIR if name in SHIPPED else ARCHIVE
    # the paper's configs; K = 3 (300 x 300 particles, ~75 cycles/s) for 40 cycles only
    config = SLASSConfig.paper(k) if k < 3 else SLASSConfig.paper(3, max_cycles=40)
    meta = json.loads((folder / f"{name}.json").read_text())
    policy = make("sb3", model=name if name in SHIPPED else archived(name))
    d = policy.describe()
    assert d["name"] == "sb3" and d["algorithm"] == meta["agent"]["algorithm"]
    assert d["path"] == str(folder / f"{name}.pt")
    rec = run_episode(config, policy, seed=1)
    if k < 3:  # seed 1 of the paper's config: every shipped agent reaches the source
        assert rec.success, (name, rec.cycles)
    else:
        assert rec.cycles == 40 and np.mean(rec.distances[-1]) < np.mean(rec.distances[0]) - 25


def test_brief_example_runs():
    rec = run_episode(SLASSConfig.paper(2), make("sb3", model=archived("ppo_K2")), seed=0)
    assert rec.cycles >= 1 and rec.policy["algorithm"] == "PPO"


@pytest.mark.parametrize(
    "route,algo,magnified", [("central", "PPO", False), ("shared", "PPO", True), ("central", "SAC", True)]
)
@pytest.mark.parametrize("fmt", ["safe", "trusted_zip"])
def test_save_load_round_trip_same_actions(route, algo, magnified, fmt, tmp_path):
    model = untrained(route, TINY, algo, magnified)
    if fmt == "safe":
        path, kw = save_agent(model, tmp_path / "m.pt", route=route), {}
    else:
        path, kw = tmp_path / "m.zip", {"route": route, "trust": True}
        model.save(str(path))
    in_memory = SB3Policy(model=model, route=route)
    loaded = SB3Policy(model=str(path), **kw)
    slow = SB3Policy(model=str(path), kernel=False, **kw)
    slow._forward = None  # SB3's model.predict, as for a network that is not a plain MLP
    assert loaded.route == route and loaded.algorithm == algo
    assert loaded._forward is not None  # the NumPy forward pass is used ...
    a = run_episode(TINY, in_memory, seed=4)
    b = run_episode(TINY, loaded, seed=4)
    c = run_episode(TINY, slow, seed=4)  # ... and agrees with model.predict
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))
    np.testing.assert_allclose(np.array(b.true_positions), np.array(c.true_positions), atol=1e-4)


def test_route_inferred_from_spaces_without_metadata(tmp_path):
    for route in ("central", "shared"):
        policy = SB3Policy(model=save_agent(untrained(route, TINY), tmp_path / f"{route}.pt"))  # no route recorded
        policy.reset(TINY, seed=0)
        env = SLASSEnv(config=TINY)
        obs, _ = env.reset(seed=0)
        d = Decision(
            observation=obs,
            agent_observations=tuple(env.core.agent_observations()),
            belief=env.belief,
            stopped=np.array(env.stopped),
            cycle=0,
            config=TINY,
        )
        assert policy.act(d).shape == (2, 2)
        assert policy._checked[(2, TINY.area, TINY.agent_observation)] == route


def test_missing_model_raises_file_not_found_naming_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_such_model"):
        SB3Policy(model="no_such_model")
    with pytest.raises(FileNotFoundError, match="missing.zip"):
        make("sb3", model=str(tmp_path / "missing.zip"))
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        make("sb3", model=str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError):
        SB3Policy()


def test_corrupt_model_raises_value_error_naming_the_path(tmp_path):
    bad = tmp_path / "corrupt.zip"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="corrupt.zip"):
        SB3Policy(model=str(bad), trust=True)
    half = tmp_path / "half.zip"
    with zipfile.ZipFile(half, "w") as zf:
        zf.writestr("data", "{}")
    with pytest.raises(ValueError, match="half.zip"):
        SB3Policy(model=str(half), algorithm="PPO", trust=True)
    (tmp_path / "badmeta.pt").write_bytes(b"x")
    (tmp_path / "badmeta.json").write_text("{not json")
    with pytest.raises(ValueError, match="badmeta.json"):
        SB3Policy(model=str(tmp_path / "badmeta.pt"))
    (tmp_path / "nometa.pt").write_bytes(b"x")  # the safe format needs its JSON to rebuild the network
    with pytest.raises(ValueError, match="nometa.json"):
        SB3Policy(model=str(tmp_path / "nometa.pt"))


def test_space_mismatch_raises_value_error_saying_k(tmp_path):
    policy = SB3Policy(model=save_agent(untrained("central", TINY), tmp_path / "k2.pt"))
    with pytest.raises(ValueError, match="K = 3"):
        run_episode(
            SLASSConfig(num_robots=3, num_robot_particles=10, num_source_particles=10, max_cycles=5), policy, seed=0
        )
    shipped = make("sb3", model=shipped_name(2))
    with pytest.raises(ValueError, match="K = 1"):
        run_episode(SLASSConfig.paper(1, max_cycles=5), shipped, seed=0)
    with pytest.raises(ValueError, match="K = 3"):
        shipped.check(SLASSConfig.paper(3))


def test_resolve_model_path_accepts_names_and_paths():
    name = shipped_name(2)
    assert resolve_model_path(name) == MODELS_DIR / f"{name}.pt"
    assert resolve_model_path(str(MODELS_DIR / name)) == MODELS_DIR / f"{name}.pt"
    assert resolve_model_path(str(MODELS_DIR / f"{name}.json")) == MODELS_DIR / f"{name}.pt"
    assert name in shipped_models()


def test_a_shipped_name_never_resolves_to_a_file_in_the_working_directory(tmp_path, monkeypatch):
    """A model file ./NAME.pt (some other agent) must not stand in for the shipped agent NAME."""
    name = shipped_name(2)
    other = shipped_name(1)
    monkeypatch.chdir(tmp_path)
    for ext in (".pt", ".json"):
        shutil.copy(MODELS_DIR / f"{other}{ext}", tmp_path / f"{name}{ext}")
    assert resolve_model_path(name) == MODELS_DIR / f"{name}.pt"
    assert resolve_model_path(f"./{name}").resolve() == tmp_path / f"{name}.pt"  # a path is a path
    assert resolve_model_path(f"./{name}.pt").resolve() == tmp_path / f"{name}.pt"
    assert resolve_model_path(f"{name}.pt").resolve() == tmp_path / f"{name}.pt"
    import policies

    recommended = recommended_agent(2)["model"]
    for ext in (".pt", ".json"):  # the recommended agent's name in the working directory, too
        shutil.copy(MODELS_DIR / f"{other}{ext}", tmp_path / f"{recommended}{ext}")
    learned = policies.make("learned", num_robots=2)
    assert Path(learned.path).resolve() == (MODELS_DIR / f"{recommended}.pt").resolve()


def test_slass_run_with_a_shipped_model(tmp_path):
    from slass_lab.cli.main import main

    rc = main(
        [
            "run",
            "--policy",
            "sb3",
            "--model",
            shipped_name(2),
            "--robots",
            "2",
            "--cycles",
            "30",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["policy"]["name"] == "sb3" and summary["cycles"] == 30
    try:  # a missing model is a usage error: exit code 2 (returned, or raised by argparse's parser.error)
        rc = main(["run", "--policy", "sb3", "--model", "nope", "--robots", "2", "--out", str(tmp_path)])
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    # --policy learned: the agent recommended for --robots (a K without one is a usage error)
    out = tmp_path / "learned"
    rc = main(["run", "--policy", "learned", "--robots", "2", "--cycles", "20", "--out", str(out), "--no-progress"])
    assert rc == 0
    described = json.loads((out / "summary.json").read_text())["policy"]
    assert Path(described["path"]).stem == recommended_agent(2)["model"]
    with pytest.raises(SystemExit) as e:
        main(["run", "--policy", "learned", "--robots", "9", "--out", str(tmp_path / "nine"), "--no-progress"])
    assert e.value.code == 2 and not (tmp_path / "nine").exists()


class _Robots:
    """A belief that puts the robot estimates where the test wants them (the network reads
    the observation only, so its directions do not depend on them; the projection reads them)."""

    def __init__(self, positions):
        self.positions = positions

    def robot_estimate(self):
        return self.positions.copy(), np.zeros((len(self.positions), 2, 2))

    def source_estimate(self):
        return np.array([100.0, 100.0]), np.eye(2)


def test_projection_option_keeps_planned_separation():
    """Two robots placed d_min + margin + 0.2 m apart along their relative heading: the raw
    directions plan them closer than d_min + margin, the projected ones keep it (eq. 12)."""
    model = untrained("central", TINY)
    raw, policy = SB3Policy(model=model), SB3Policy(model=model, project=True)
    assert policy.describe()["project"] is True and raw.describe()["project"] is False
    need = TINY.d_min + policy.separation_margin
    env = SLASSEnv(config=TINY)
    obs, _ = env.reset(seed=1)
    checked = 0
    for cycle in range(10):
        d = Decision(
            observation=obs,
            agent_observations=tuple(env.core.agent_observations()),
            belief=env.belief,
            stopped=np.array(env.stopped),
            cycle=cycle,
            config=TINY,
        )
        units = raw.act(d) / np.linalg.norm(raw.act(d), axis=1, keepdims=True)
        closing = units[0] - units[1]  # robot 0's motion relative to robot 1
        obs, *_ = env.step(raw.act(d).reshape(-1))
        if np.linalg.norm(closing) < 0.3:
            continue  # near-parallel headings: no placement makes them close in on each other
        positions = np.array([[50.0, 50.0], [50.0, 50.0]])
        positions[1] += (need + 0.2) * closing / np.linalg.norm(closing)
        placed = replace(d, belief=_Robots(positions))
        planned_raw = positions + TINY.step_length * units
        assert np.linalg.norm(planned_raw[0] - planned_raw[1]) < need  # the raw plan breaks d_min + margin
        a = policy.act(placed)
        planned = positions + TINY.step_length * a
        assert policy.last_feasible
        assert np.linalg.norm(planned[0] - planned[1]) >= need - 1e-9
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0)  # unit actions: the robots still move
        checked += 1
    assert checked >= 3  # the premise held on enough cycles for the check to mean something
    with pytest.raises(ValueError):
        SB3Policy(model=model, separation_margin=-1)


# ---------------------------------------------------------------------- model files are code unless they are data
class _TouchOnUnpickle:
    """Unpickling this creates ``marker``: the stand-in for arbitrary code in a model file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def crafted_zip(path: Path, marker: Path) -> Path:
    """An SB3-looking zip whose ``data`` holds a pickle that creates ``marker`` when unpickled."""
    payload = base64.b64encode(pickle.dumps(_TouchOnUnpickle(marker))).decode()
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", json.dumps({"policy_class": {":type:": "<class 'abc.ABCMeta'>", ":serialized:": payload}}))
        zf.writestr("_stable_baselines3_version", "2.9.2")
    return path


def test_shipped_agents_are_in_the_safe_format():
    assert not list(MODELS_DIR.glob("*.zip"))
    for name in [*SHIPPED, "mi_imitation_any_K"]:
        meta = json.loads((MODELS_DIR / f"{name}.json").read_text())
        assert meta["agent"]["weights_sha256"] == hashlib.sha256((MODELS_DIR / f"{name}.pt").read_bytes()).hexdigest()
        # an imitation of MI (DAgger) is a PPO actor network trained by supervised rounds
        expected = "PPO" if meta["algorithm"] == "DAgger" else meta["algorithm"]
        assert meta["agent"]["algorithm"] == expected and meta["agent"]["route"] == meta["route"]


def test_crafted_zip_runs_no_code_without_trust(tmp_path):
    from slass_lab.cli.main import main

    marker = tmp_path / "code_ran"
    path = crafted_zip(tmp_path / "evil.zip", marker)
    for load in (
        lambda: SB3Policy(model=str(path)),
        lambda: make("sb3", model=str(path)),
        lambda: SB3Policy(model=path),
    ):
        with pytest.raises(ValueError, match=r"evil\.zip.*unpickles Python objects.*trust=True"):
            load()
    for argv in (
        ["run", "--policy", "sb3", "--model", str(path), "--robots", "2", "--out", str(tmp_path / "o")],
        ["compare", "--policies", f"sb3:{path}", "--robots", "2", "--trials", "1", "--out", str(tmp_path / "c")],
    ):
        try:
            rc = main(argv + ["--no-progress"])
        except SystemExit as e:
            rc = e.code
        assert rc == 2
    assert not marker.exists()
    # the fault is real: trusting the same file runs its code
    try:
        SB3Policy(model=str(path), trust=True)
    except ValueError:
        pass
    assert marker.exists()


def test_crafted_weights_run_no_code_even_with_a_matching_hash(tmp_path):
    import torch

    marker = tmp_path / "code_ran"
    good = save_agent(untrained("central", TINY), tmp_path / "good.pt")
    evil = tmp_path / "evil.pt"
    torch.save({"w": _TouchOnUnpickle(marker)}, evil)
    meta = json.loads(good.with_suffix(".json").read_text())
    meta["agent"]["weights_sha256"] = hashlib.sha256(evil.read_bytes()).hexdigest()  # the attacker wrote both
    evil.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"evil\.pt do not load"):
        SB3Policy(model=str(evil))
    assert not marker.exists()
    torch.load(evil, weights_only=False)  # the fault is real: a plain torch.load runs it
    assert marker.exists()


@pytest.mark.parametrize(
    "algo, edit, field",
    [
        ("SAC", lambda a: a["policy_kwargs"].update(n_critics=10**12), "n_critics"),
        ("PPO", lambda a: a.update(net_arch=[2**40]), "net_arch"),
        ("PPO", lambda a: a.update(net_arch=[64] * 100), "net_arch"),
        ("PPO", lambda a: a["policy_kwargs"].update(squash_output=True), "squash_output"),
        ("SAC", lambda a: a.update(net_arch=[4096] * 16), "parameters"),  # within each bound, 20 GB in all
        ("SAC", lambda a: a["action_space"].update(high=[float("inf")] * len(a["action_space"]["high"])), "finite"),
        (
            "PPO",
            lambda a: a["observation_space"].update(shape=[float(a["observation_space"]["shape"][0]) + 0.7]),
            "shape",
        ),
    ],
)
def test_a_json_with_a_valid_hash_but_absurd_sizes_is_refused_before_allocating(tmp_path, algo, edit, field):
    """The attacker wrote both files (the hash matches): sizes and options are still bounded, so
    nothing is allocated and the loader names the field (slass compare then exits 2)."""
    path = save_agent(untrained("central", TINY, algo=algo), tmp_path / "m.pt")
    meta = json.loads(path.with_suffix(".json").read_text())
    edit(meta["agent"])
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=field):
        SB3Policy(model=path)


def test_metadata_of_another_model_is_refused_or_ignored(tmp_path):
    a = save_agent(untrained("central", TINY), tmp_path / "a.pt", route="central")
    save_agent(untrained("shared", TINY), tmp_path / "b.pt", {"num_robots": 9}, route="shared")
    shutil.copy(tmp_path / "b.json", tmp_path / "a.json")  # b's metadata beside a: refused by the hash
    with pytest.raises(ValueError, match=r"a\.pt .*does not match its metadata .*a\.json"):
        SB3Policy(model=str(a))
    # a run directory's metadata.json never changes how a model beside it loads
    run = tmp_path / "run"
    run.mkdir()
    model = untrained("central", TINY)
    model.save(str(run / "final_model.zip"))
    save_agent(model, run / "final_model.pt")
    (run / "metadata.json").write_text(json.dumps({"algorithm": "SAC", "route": "shared", "num_robots": 5}))
    for policy in (SB3Policy(model=run / "final_model.zip", trust=True), SB3Policy(model=run / "final_model.pt")):
        assert policy.algorithm == "PPO" and policy.route is None and "num_robots" not in policy.metadata
        policy.check(TINY)  # central, from the spaces


def test_weights_that_do_not_match_their_json_are_refused(tmp_path):
    path = save_agent(untrained("central", TINY), tmp_path / "m.pt")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"m\.pt .*sha256"):
        SB3Policy(model=path)
    shutil.copy(save_agent(untrained("central", TINY, magnified=True), tmp_path / "other.pt"), path)
    with pytest.raises(ValueError, match=r"m\.pt .*sha256"):  # another model's weights under this name
        SB3Policy(model=path)


@pytest.mark.parametrize(
    "key,value",
    [
        ("activation", "os.system"),
        ("features_extractor", "builtins.eval"),
        ("algorithm", "DQN"),
        ("policy_kwargs", {"optimizer_class": "torch.optim.SGD"}),
        ("net_arch", ["64"]),
        ("observation_space", {"shape": [3], "dtype": "object", "low": [0], "high": [1]}),
    ],
)
def test_agent_json_rebuilds_only_whitelisted_parts(key, value, tmp_path):
    path = save_agent(untrained("central", TINY), tmp_path / "m.pt")
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["agent"][key] = value
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"m\.json"):
        SB3Policy(model=path)


def test_convert_zip_gives_a_safe_agent_with_the_same_actions(tmp_path):
    model = untrained("central", TINY, "SAC")
    model.save(str(tmp_path / "m.zip"))
    (tmp_path / "m.json").write_text(json.dumps({"name": "m", "route": "central", "num_robots": 2}))
    out = convert_zip(tmp_path / "m.zip")
    meta = json.loads(out.with_suffix(".json").read_text())
    assert out == tmp_path / "m.pt" and meta["num_robots"] == 2 and meta["agent"]["route"] == "central"
    a = run_episode(TINY, SB3Policy(model=model), seed=5)
    b = run_episode(TINY, SB3Policy(model=out), seed=5)
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))


def test_a_shared_model_in_memory_runs_on_the_episodes_neighbours_layout():
    """The training-time evaluation hands the model in memory (no record) to SB3Policy: it
    must run on the evaluation config's "neighbours" layout, not switch it to "indexed"
    (which killed every ppo-shared --agent-observation neighbours run at its first evaluation)."""
    cfg = TINY.replace(num_robots=3, agent_observation="neighbours")
    model = untrained("shared", cfg)
    policy = SB3Policy(model=model, route="shared")
    assert policy.episode_config(cfg).agent_observation == "neighbours"
    rec = run_episode(cfg, policy, seed=0)
    assert rec.cycles >= 1


class _Belief:
    """A belief reduced to its estimates (what the approach slots read)."""

    def __init__(self, robots, source, spread):
        self.robots, self.source, self.cov = (
            np.asarray(robots, float),
            np.asarray(source, float),
            np.eye(2) * spread**2 / 2,
        )

    def robot_estimate(self):
        return self.robots, np.zeros((len(self.robots), 2, 2))

    def source_estimate(self):
        return self.source, self.cov


@pytest.mark.parametrize("k", [1, 3, 5])
def test_approach_option_takes_slots_near_the_source(k):
    """approach=True: the robots in the approach zone head for their slots (policies.approach),
    the others keep the network's directions; a lone robot (K = 1) keeps the network's, bit for bit."""
    from policies.approach import approach_directions

    cfg = SLASSConfig(num_robots=k, num_robot_particles=10, num_source_particles=10, max_cycles=30)
    model = untrained("central", cfg)
    plain, slots = SB3Policy(model=model), SB3Policy(model=model, approach=True)
    assert slots.describe()["approach"] is True and "approach" not in plain.describe()
    env = SLASSEnv(config=cfg)
    obs, _ = env.reset(seed=0)
    source = np.array([100.0, 100.0])
    robots = source + np.array([[6.0 + 3 * i, 2.0 * i] for i in range(k)])  # the first ones near the ring
    robots[-1] = (20.0, 20.0) if k > 1 else robots[-1]  # far away: not in the zone
    stopped = np.zeros(k, dtype=bool)
    d = Decision(obs, tuple(env.core.agent_observations()), _Belief(robots, source, 1.0), stopped, 0, cfg)
    for p in (plain, slots):
        p.reset(cfg, seed=0)
    a_plain, a_slots = plain.act(d), slots.act(d)
    if k == 1:
        np.testing.assert_array_equal(a_plain, a_slots)
        return
    want, in_zone = approach_directions(robots, source, 1.0, stopped, cfg.stop_radius, cfg.d_min, cfg.step_length)
    assert in_zone[:2].all() and not in_zone[-1]
    np.testing.assert_allclose(a_slots[in_zone], want[in_zone])
    np.testing.assert_array_equal(a_slots[~in_zone], a_plain[~in_zone])
    # far from the source nobody is in the zone: the decision is the network's, bit for bit
    far = Decision(obs, d.agent_observations, _Belief(robots - 60.0, source, 1.0), stopped, 1, cfg)
    np.testing.assert_array_equal(slots.act(far), plain.act(far))
