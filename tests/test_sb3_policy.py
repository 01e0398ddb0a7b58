"""`policies.sb3_policy.SB3Policy`: shipped models load and act, save-load round trips,
the NumPy forward pass matches SB3, and bad models fail with clear errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from policies import make, run_episode  # noqa: E402
from policies.base import Decision  # noqa: E402
from policies.sb3_policy import MODELS_DIR, SB3Policy, resolve_model_path, shipped_models  # noqa: E402
from slass_env.envs.gym_env import SLASSEnv  # noqa: E402
from slass_env.envs.pz_env import SLASSParallelEnv  # noqa: E402
from slass_env.model.config import SLASSConfig  # noqa: E402

TINY = SLASSConfig(num_robots=2, num_robot_particles=10, num_source_particles=10, max_cycles=30)

#: the shipped models and the K they were trained for
SHIPPED = {"sac_K1": 1, "ppo_K2": 2, "sac_K2": 2, "ppo_K3": 3}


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
        from train.features import MagnifiedObs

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
    assert set(SHIPPED) <= set(shipped_models())
    for name, k in SHIPPED.items():
        meta = json.loads((MODELS_DIR / f"{name}.json").read_text())
        for key in ("command", "total_timesteps", "wall_time_s", "libraries", "git_commit", "algorithm", "route"):
            assert meta.get(key) is not None, (name, key)
        assert meta["num_robots"] == k and meta["command"].startswith("slass train ")


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_models_load_and_finish_an_episode(name):
    k = SHIPPED[name]
    # the paper's configs; K = 3 (300 x 300 particles, ~75 cycles/s) for 40 cycles only
    config = SLASSConfig.paper(k) if k < 3 else SLASSConfig.paper(3, max_cycles=40)
    meta = json.loads((MODELS_DIR / f"{name}.json").read_text())
    policy = make("sb3", path=name)
    d = policy.describe()
    assert d["name"] == "sb3" and d["algorithm"] == meta["algorithm"] and d["path"] == str(MODELS_DIR / f"{name}.zip")
    rec = run_episode(config, policy, seed=1)
    if k < 3:  # seed 1 of the paper's config: every shipped agent reaches the source
        assert rec.success, (name, rec.cycles)
    else:
        assert rec.cycles == 40 and np.mean(rec.distances[-1]) < np.mean(rec.distances[0]) - 25
    assert np.mean(rec.decision_time) < 5e-3


def test_brief_example_runs():
    rec = run_episode(SLASSConfig.paper(2), make("sb3", path="ppo_K2"), seed=0)
    assert rec.cycles >= 1 and rec.policy["algorithm"] == "PPO"


@pytest.mark.parametrize(
    "route,algo,magnified", [("central", "PPO", False), ("shared", "PPO", True), ("central", "SAC", True)]
)
def test_save_load_round_trip_same_actions(route, algo, magnified, tmp_path):
    model = untrained(route, TINY, algo, magnified)
    path = tmp_path / "m.zip"
    model.save(str(path))
    in_memory = SB3Policy(model=model, route=route)
    loaded = SB3Policy(path=str(path), route=route)
    slow = SB3Policy(path=str(path), route=route, fast=False)
    assert loaded._forward is not None  # the NumPy forward pass is used ...
    a = run_episode(TINY, in_memory, seed=4)
    b = run_episode(TINY, loaded, seed=4)
    c = run_episode(TINY, slow, seed=4)  # ... and agrees with model.predict
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))
    np.testing.assert_allclose(np.array(b.true_positions), np.array(c.true_positions), atol=1e-4)


def test_route_inferred_from_spaces_without_metadata(tmp_path):
    for route in ("central", "shared"):
        model = untrained(route, TINY)
        model.save(str(tmp_path / f"{route}.zip"))
        policy = SB3Policy(path=str(tmp_path / f"{route}.zip"))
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
        assert policy._checked[(2, TINY.area)] == route


def test_missing_model_raises_file_not_found_naming_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_such_model"):
        SB3Policy(path="no_such_model")
    with pytest.raises(FileNotFoundError, match="missing.zip"):
        make("sb3", path=str(tmp_path / "missing.zip"))
    with pytest.raises(ValueError):
        SB3Policy()


def test_corrupt_model_raises_value_error_naming_the_path(tmp_path):
    bad = tmp_path / "corrupt.zip"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="corrupt.zip"):
        SB3Policy(path=str(bad))
    half = tmp_path / "half.zip"
    with zipfile.ZipFile(half, "w") as zf:
        zf.writestr("data", "{}")
    with pytest.raises(ValueError, match="half.zip"):
        SB3Policy(path=str(half), algorithm="PPO")
    (tmp_path / "badmeta.zip").write_bytes(b"x")
    (tmp_path / "badmeta.json").write_text("{not json")
    with pytest.raises(ValueError, match="badmeta.json"):
        SB3Policy(path=str(tmp_path / "badmeta.zip"))


def test_space_mismatch_raises_value_error_saying_k(tmp_path):
    model = untrained("central", TINY)
    model.save(str(tmp_path / "k2.zip"))
    policy = SB3Policy(path=str(tmp_path / "k2.zip"))
    with pytest.raises(ValueError, match="K = 3"):
        run_episode(
            SLASSConfig(num_robots=3, num_robot_particles=10, num_source_particles=10, max_cycles=5), policy, seed=0
        )
    shipped = make("sb3", path=shipped_name(2))
    with pytest.raises(ValueError, match="K = 1"):
        run_episode(SLASSConfig.paper(1, max_cycles=5), shipped, seed=0)


def test_resolve_model_path_accepts_names_and_paths():
    name = shipped_name(2)
    assert resolve_model_path(name) == MODELS_DIR / f"{name}.zip"
    assert resolve_model_path(str(MODELS_DIR / name)) == MODELS_DIR / f"{name}.zip"
    assert name in shipped_models()


def test_slass_run_with_a_shipped_model(tmp_path):
    from slass_cli.main import main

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


def test_projection_option_keeps_planned_separation(tmp_path):
    model = untrained("central", TINY)
    policy = SB3Policy(model=model, project=True)
    assert policy.describe()["project"] is True
    env = SLASSEnv(config=TINY)
    obs, _ = env.reset(seed=1)
    policy.reset(TINY, seed=0)
    for _ in range(10):
        d = Decision(
            observation=obs,
            agent_observations=tuple(env.core.agent_observations()),
            belief=env.belief,
            stopped=np.array(env.stopped),
            cycle=0,
            config=TINY,
        )
        a = policy.act(d)
        robots, _ = env.belief.robot_estimate()
        planned = robots + a * TINY.step_length
        assert not policy.last_feasible or np.linalg.norm(planned[0] - planned[1]) >= TINY.d_min + 0.5 - 1e-9
        obs, *_ = env.step(a.reshape(-1))
    with pytest.raises(ValueError):
        SB3Policy(model=model, separation_margin=-1)
