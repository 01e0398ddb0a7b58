"""Training routes (PPO / SAC centralised, shared PPO via SuperSuit): smoke runs on tiny
configs, same seed -> same weights, the run record, and the command line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

from policies import run_episode  # noqa: E402
from policies.learned import names as agent_names  # noqa: E402
from policies.learned.policy import SB3Policy  # noqa: E402
from slass_env.envs.gym_env import SLASSEnv  # noqa: E402
from slass_env.model.config import SLASSConfig  # noqa: E402
from train import envs, evaluation, flags, ppo_central, ppo_shared, sac_central  # noqa: E402
from train.cli import main as train_main  # noqa: E402

TINY = dict(
    num_robots=2,
    num_robot_particles=10,
    num_source_particles=10,
    max_cycles=50,
    eval_num_robot_particles=10,
    eval_num_source_particles=10,
    progress=False,
    checkpoint_freq=0,
)


def tiny_args(module, tmp_path, **over):
    fields = dict(TINY, out=str(tmp_path), eval_freq=0, n_eval_episodes=1, n_eval_random_source=1)
    if module is sac_central:
        fields.update(total_timesteps=200, learning_starts=100, batch_size=32, buffer_size=1000, net_arch=(16, 16))
    else:
        fields.update(total_timesteps=128, n_steps=64, batch_size=32, n_epochs=2, net_arch=(16, 16))
    fields.update(over)
    return module.Args(**fields)


def params(model) -> dict:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def same_params(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)


@pytest.mark.parametrize(
    "module,route",
    [
        pytest.param(ppo_central, "central", marks=pytest.mark.slow),
        (sac_central, "central"),
        pytest.param(ppo_shared, "shared", marks=pytest.mark.slow),
    ],
)
def test_smoke_run_writes_model_metadata_checkpoints_and_eval(module, route, tmp_path):
    args = tiny_args(module, tmp_path, eval_freq=100, checkpoint_freq=100, run_name="run")
    out = module.train(args, argv=["--tiny"])
    run = tmp_path / "run"
    assert (run / "final_model.zip").is_file() and (run / "best_model.zip").is_file()  # SB3 checkpoints
    for agent in ("final_model", "best_model"):  # the agents, in the safe format
        assert (run / f"{agent}.pt").is_file()
        assert json.loads((run / f"{agent}.json").read_text())["agent"]["route"] == route
    assert out["model_path"] == run / "best_model.pt"
    assert list((run / "checkpoints").glob("*.zip"))
    assert list((tmp_path / "tensorboard").glob("run_*/events.out.tfevents.*"))
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["route"] == route and meta["num_robots"] == 2
    assert meta["total_timesteps"] >= args.total_timesteps
    assert meta["command"].startswith("slass train ") and meta["argv"] == ["--tiny"]
    assert meta["libraries"]["stable_baselines3"] and "git_commit" in meta and meta["wall_time_s"] > 0
    assert meta["eval_history"] and meta["final_eval"]["paper"]["episodes"] == 1
    assert meta["eval_seeds"]["paper"][0] == evaluation.EVAL_SEED_BASE
    # the trained model runs as a policy on an episode
    policy = SB3Policy(model=out["model_path"])
    assert policy.route == route and policy.algorithm == meta["algorithm"]
    cfg = SLASSConfig(num_robots=2, num_robot_particles=10, num_source_particles=10, max_cycles=20)
    rec = run_episode(cfg, policy, seed=3)
    assert rec.cycles == 20 or rec.success


@pytest.mark.parametrize("module", [ppo_central, sac_central, ppo_shared])
def test_same_seed_same_weights(module, tmp_path):
    a = module.train(tiny_args(module, tmp_path / "a", seed=7))["model"]
    b = module.train(tiny_args(module, tmp_path / "b", seed=7))["model"]
    assert same_params(params(a), params(b))
    # and training did something: the same seed trained for another number of updates has other
    # weights (PPO: one step past a rollout of every env, so a second rollout and update; SAC:
    # stopped at learning_starts, before any gradient step)
    steps = 100 if module is sac_central else a.n_steps * a.n_envs + 1
    other = module.train(tiny_args(module, tmp_path / "c", seed=7, total_timesteps=steps))["model"]
    assert not same_params(params(a), params(other))


def test_different_seed_different_weights(tmp_path):
    a = ppo_shared.train(tiny_args(ppo_shared, tmp_path / "a", seed=1))["model"]
    b = ppo_shared.train(tiny_args(ppo_shared, tmp_path / "b", seed=2))["model"]
    assert not same_params(params(a), params(b))


def test_ship_as_copies_model_and_metadata(tmp_path, monkeypatch):
    monkeypatch.setattr(agent_names, "MODELS_DIR", tmp_path / "models")
    out = ppo_central.train(tiny_args(ppo_central, tmp_path, ship_as="tiny_K2", ship_model="final"))
    assert out["model_path"] == tmp_path / "models" / "tiny_K2.pt"
    assert not list((tmp_path / "models").glob("*.zip"))
    meta = json.loads((tmp_path / "models" / "tiny_K2.json").read_text())
    assert meta["name"] == "tiny_K2" and meta["shipped_checkpoint"] == "final" and meta["checkpoint"] == "final"
    policy = SB3Policy(model="tiny_K2")  # by name, from MODELS_DIR
    assert policy.describe()["num_robots"] == 2 and policy.path == out["model_path"]
    obs = np.zeros((1, *policy.obs_shape), dtype=np.float32)
    assert np.array_equal(policy._predict(obs), SB3Policy(model=out["model"])._predict(obs))


def test_seeds_disjoint():
    ev = set(evaluation.eval_seeds(1000)) | {evaluation.EVAL_SEED_BASE + 500_000 + j for j in range(1000)}
    tr = {envs.train_env_seed(s, i) for s in range(50) for i in range(8)}
    assert not ev & tr
    assert min(tr) > max(range(1000))  # report seeds 0..N-1 are used by neither
    with pytest.raises(ValueError):
        envs.train_env_seed(0, 1000)


def test_random_source_env_is_seeded_and_keeps_spaces():
    cfg = SLASSConfig(num_robots=2, num_robot_particles=10, num_source_particles=10)
    env = envs.RandomSourceEnv(cfg, paper_fraction=0.0)
    core = env.unwrapped.core
    env.reset(seed=5)
    s1 = env.unwrapped.true_source_position.copy()
    env.reset(seed=5)
    assert np.array_equal(s1, env.unwrapped.true_source_position)
    env.reset()
    assert not np.array_equal(s1, env.unwrapped.true_source_position)
    assert np.min(np.hypot(*(cfg.starts_array - env.unwrapped.true_source_position).T)) >= 20.0
    assert env.unwrapped.core is core  # episodes vary through the reset option, the core is never replaced
    assert env.observation_space.shape == SLASSEnv(config=cfg).observation_space.shape


def test_every_field_has_a_flag_and_a_doc():
    for module in (ppo_central, sac_central, ppo_shared):
        parser = flags.build_parser(module.Args, "x")
        by_dest = {a.dest: a for a in parser._actions}
        for f in dataclasses.fields(module.Args):
            assert f.name in by_dest and f.metadata["help"], f.name
        args = flags.parse_args(
            module.Args,
            ["--num-robots", "3", "--net-arch", "32", "32", "--num-robot-particles", "none", "--no-randomize-source"],
            "x",
            check=envs.check_configs,
        )
        assert args.num_robots == 3 and args.net_arch == (32, 32)
        assert args.num_robot_particles is None and args.randomize_source is False


def test_source_recovery_and_reward_estimate_reach_training_and_evaluation_configs():
    """--source-recovery: the filters of the training and the evaluation episodes recover;
    --reward-estimate: the training reward only; both off by default (the paper's)."""
    for module in (ppo_central, sac_central, ppo_shared):
        plain = flags.parse_args(module.Args, ["--num-robots", "1"], "x", check=envs.check_configs)
        on = flags.parse_args(
            module.Args,
            ["--num-robots", "1", "--source-recovery", "--reward-estimate", "2"],
            "x",
            check=envs.check_configs,
        )
        assert not envs.train_config(plain).source_recovery and not envs.eval_config(plain).source_recovery
        assert envs.train_config(on).source_recovery and envs.eval_config(on).source_recovery
        assert envs.train_config(on).reward_estimate == 2.0 and envs.eval_config(on).reward_estimate == 0.0
        assert envs.eval_config(plain) == SLASSConfig.paper(1)  # the paper's evaluation episodes, as before


def test_cli_bad_arguments_exit_2(capsys):
    assert train_main([]) == 2
    assert train_main(["dqn"]) == 2
    assert train_main(["ppo", "--no-such-flag"]) == 2
    assert "usage:" in capsys.readouterr().err
    assert train_main(["sac", "--num-robots", "0"]) == 2
    assert train_main(["ppo", "--help"]) == 0
    from slass_lab.cli.main import main as slass_main

    assert slass_main(["train", "ppo-shared", "--total-timesteps", "x"]) == 2


def test_import_train_loads_neither_torch_nor_sb3():
    """``import train`` and its light modules (flags, args, envs, the scripts, the CLI) leave
    torch and Stable-Baselines3 unloaded: they load when a run starts."""
    import subprocess
    import sys

    modules = ["train", "train.flags", "train.args", "train.envs", "train.cli", "train.ppo"]
    modules += ["train.ppo_central", "train.sac_central", "train.ppo_shared", "train.dagger_central", "train.imitation"]
    code = (
        f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'supersuit') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_shared_sections_written_once_and_grouped_in_help():
    from train.args import EnvArgs, EvalArgs, RunArgs
    from train.ppo import PPOArgs

    for module in (ppo_central, sac_central, ppo_shared):
        names = {f.name for f in dataclasses.fields(module.Args)}
        for section in (RunArgs, EnvArgs, EvalArgs):
            assert issubclass(module.Args, section)
            assert {f.name for f in dataclasses.fields(section)} <= names
        text = flags.build_parser(module.Args, "x").format_help()
        titles = ("Run:", "Environment (training episodes):", "Rewards and training envs", "Evaluation (the paper's")
        for title in titles:
            assert title in text, (module.__name__, title)
    assert issubclass(ppo_central.Args, PPOArgs) and issubclass(ppo_shared.Args, PPOArgs)
    # a script overrides a shared default where it differs
    assert [m.Args().total_timesteps for m in (ppo_central, sac_central, ppo_shared)] == [200_000, 60_000, 400_000]
    assert (ppo_central.Args().n_steps, ppo_shared.Args().n_steps) == (256, 128)
    assert (ppo_central.Args().num_envs, sac_central.Args().num_envs) == (16, 4)


def test_direct_args_are_checked_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match="--activation"):
        ppo_central.train(tiny_args(ppo_central, tmp_path, activation="gelu"))
    with pytest.raises(ValueError, match="--gamma"):
        sac_central.train(tiny_args(sac_central, tmp_path, gamma=1.5))
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("module", [ppo_central, sac_central, ppo_shared])
def test_an_out_that_is_a_file_and_a_ship_name_with_a_path_are_refused_before_training(module, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    with pytest.raises(ValueError, match="--out"):
        module.train(tiny_args(module, afile))
    for bad in ("../elsewhere", "/tmp/x", "name.pt", ""):
        with pytest.raises(ValueError, match="--ship-as"):
            module.train(tiny_args(module, tmp_path / "runs", ship_as=bad))
    assert afile.read_text() == "keep\n" and not (tmp_path / "runs").exists()  # nothing written


def test_slass_train_gives_the_usage_error_for_them(tmp_path, capsys):
    from slass_lab.cli.main import main

    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    assert main(["train", "ppo", "--out", str(afile)]) == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "--out" in err
    assert main(["train", "dagger", "--ship-as", "../x", "--out", str(tmp_path / "r")]) == 2
    assert "--ship-as" in capsys.readouterr().err and not (tmp_path / "r").exists()
