"""DAgger (imitation of MI): labelled episodes, the fit, the script's run, resume and record."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from helpers import TINY_DAGGER  # noqa: E402

from policies import Decision, make  # noqa: E402
from policies.learned.policy import SB3Policy  # noqa: E402
from slass_env.envs.gym_env import SLASSEnv  # noqa: E402
from slass_env.model.config import SLASSConfig  # noqa: E402
from train import dagger_central, envs, evaluation, imitation  # noqa: E402
from train.cli import main as train_main  # noqa: E402

SMALL = SLASSConfig(num_robots=1, num_robot_particles=20, num_source_particles=20, max_cycles=40)


def tiny_args(tmp_path, **over):
    return dagger_central.Args(**{**TINY_DAGGER, "out": str(tmp_path), **over})


def test_episode_seeds_are_disjoint_from_training_evaluation_and_reports():
    ours = {imitation.episode_seed(s, r, e) for s in range(10) for r in range(3) for e in range(0, 10_000, 97)}
    rl = {envs.train_env_seed(s, i) for s in range(50) for i in range(16)}
    ev = set(evaluation.eval_seeds(1000)) | {evaluation.RANDOM_SOURCE_EVAL_SEED_BASE + j for j in range(1000)}
    assert not ours & (rl | ev) and min(ours) > 1000
    assert len({imitation.episode_seed(0, r, e) for r in range(10) for e in (0, 9_999)}) == 20
    for bad in ((0, 10, 0), (0, 0, 10_000), (-1, 0, 0)):
        with pytest.raises(ValueError, match="round"):
            imitation.episode_seed(*bad)


def test_an_expert_driven_episode_stores_mis_own_decisions_and_replays(tmp_path):
    task = imitation.EpisodeTask(config=SMALL, seed=3_000_017, randomize_source=True, paper_source_fraction=0.0)
    ep = imitation.labelled_episode(task)
    again = imitation.labelled_episode(task)
    assert np.array_equal(ep.observations, again.observations) and np.array_equal(ep.labels, again.labels)
    assert ep.observations.dtype == ep.labels.dtype == np.float32 and ep.labels.shape == (len(ep.observations), 2)
    # replay by hand: the stored observations are the env's and the labels MI's decisions on them
    mi = make("mi")
    config = mi.episode_config(SMALL)
    env = envs.RandomSourceEnv(config, 0.0)
    obs, _ = env.reset(seed=task.seed)
    mi.reset(env.unwrapped.config, seed=task.seed)
    for t in range(len(ep.labels)):
        assert np.array_equal(obs, ep.observations[t])
        action = np.asarray(mi.act(Decision.from_env(env.unwrapped, obs)), dtype=float).ravel()
        assert np.array_equal(action.astype(np.float32), ep.labels[t])
        obs, *_ = env.step(action)
    # a learner-driven episode: the same first state, MI's labels, another trajectory
    from policies.learned.format import save_agent

    model = dagger_central.make_model(tiny_args(tmp_path), SMALL)
    path = save_agent(model, tmp_path / "learner.pt", {"num_robots": 1}, "central")
    led = imitation.labelled_episode(
        imitation.EpisodeTask(
            config=SMALL, seed=task.seed, randomize_source=True, paper_source_fraction=0.0, learner=str(path)
        )
    )
    assert np.array_equal(led.observations[0], ep.observations[0]) and np.array_equal(led.labels[0], ep.labels[0])
    assert not np.array_equal(led.observations[5], ep.observations[5])  # the untrained network drove elsewhere


@pytest.mark.slow
def test_collect_gives_the_same_data_with_any_number_of_workers(tmp_path):
    from policies.learned.format import save_agent

    learner = save_agent(dagger_central.make_model(tiny_args(tmp_path), SMALL), tmp_path / "l.pt", {"num_robots": 1})
    tasks = [
        imitation.EpisodeTask(
            config=SMALL,
            seed=imitation.episode_seed(0, e % 2, e),
            randomize_source=True,
            paper_source_fraction=0.25,
            learner=None if e % 2 == 0 else str(learner),
        )
        for e in range(6)
    ]
    one, two = imitation.collect(tasks, 1), imitation.collect(tasks, 2)
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.observations, b.observations) and np.array_equal(a.labels, b.labels)
        assert a.success == b.success


def test_an_episode_that_raises_in_a_collector_stops_the_collection_naming_it(tmp_path):
    """The collectors run on the local pool of slass_env.parallel: an exception in one is raised
    in the trainer with the episode, its seed and the worker's traceback (never a silent gap)."""
    ok = imitation.EpisodeTask(config=SMALL, seed=3_000_001, randomize_source=False, paper_source_fraction=0.0)
    bad = imitation.EpisodeTask(
        config=SMALL, seed=3_000_002, randomize_source=False, paper_source_fraction=0.0, learner=str(tmp_path / "no.pt")
    )
    with pytest.raises(RuntimeError, match=r"episode 1 \(seed 3000002\) failed:[\s\S]*FileNotFoundError"):
        imitation.collect([ok, bad], 2)


def test_fit_actor_learns_the_labels_and_leaves_the_value_net_alone():
    import torch

    torch.manual_seed(0)
    model = dagger_central.make_model(tiny_args(".", net_arch=(32, 32)), SMALL)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(1000, model.observation_space.shape[0])).astype(np.float32)
    labels = np.stack([np.cos(3 * obs[:, 0]), np.sin(3 * obs[:, 0])], axis=1).astype(np.float32)
    value_before = {k: v.clone() for k, v in model.policy.state_dict().items() if "value" in k or k == "log_std"}
    with torch.no_grad():
        before = float(
            ((imitation.actor_mean(model.policy, torch.from_numpy(obs)) - torch.from_numpy(labels)) ** 2).mean()
        )
    loss = imitation.fit_actor(model.policy, obs, labels, epochs=40, learning_rate=3e-3, batch_size=128, rng=rng)
    assert loss < 0.1 * before
    after = model.policy.state_dict()
    assert value_before and all(torch.equal(v, after[k]) for k, v in value_before.items())


def test_a_run_writes_rounds_agents_and_record_and_resumes_to_the_same_weights(tmp_path):
    out = dagger_central.train(tiny_args(tmp_path / "a"))
    run_dir = out["run_dir"]
    for name in ("data_0.npz", "data_1.npz", "policy_0.pt", "policy_1.pt", "eval_0.json", "eval_1.json"):
        assert (run_dir / "rounds" / name).exists(), name
    meta = json.loads((run_dir / "metadata.json").read_text())
    assert meta["algorithm"] == "DAgger" and meta["expert"] == "mi" and meta["route"] == "central"
    assert [h["driver"] for h in meta["eval_history"]] == ["mi", "network"]
    with np.load(run_dir / "rounds" / "data_1.npz") as z:
        assert list(z["seeds"]) == [imitation.episode_seed(0, 1, e) for e in range(2)]
    n = sum(len(np.load(run_dir / "rounds" / f"data_{r}.npz")["labels"]) for r in (0, 1))
    assert meta["total_timesteps"] == n
    policy = SB3Policy(model=str(out["model_path"]))
    assert policy.describe()["num_robots"] == 1
    env = SLASSEnv(config=SMALL)
    obs, _ = env.reset(seed=0)
    assert policy.act(Decision.from_env(env, obs)).shape == (1, 2)
    # round 0 alone, then resumed to round 1: the same data and weights as the run in one go
    dagger_central.train(tiny_args(tmp_path / "b", rounds=0))
    resumed = dagger_central.train(tiny_args(tmp_path / "b", rounds=1, resume=True))
    resumed_meta = json.loads((resumed["run_dir"] / "metadata.json").read_text())
    assert resumed_meta["finished_rounds_at_start"] == 1 and resumed_meta["total_timesteps"] == n
    a, b = out["model"].policy.state_dict(), resumed["model"].policy.state_dict()
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    # resumed with other evaluation settings: the finished rounds are evaluated again, nothing retrained
    before = json.loads((resumed["run_dir"] / "rounds" / "eval_0.json").read_text())
    again = dagger_central.train(tiny_args(tmp_path / "b", rounds=1, resume=True, n_eval_episodes=2))
    after = json.loads((again["run_dir"] / "rounds" / "eval_0.json").read_text())
    assert before["paper"]["episodes"] == 1 and after["paper"]["episodes"] == 2
    assert after["fit_loss"] == before["fit_loss"] and after["eval_seeds"]["sets"]["paper"] == [1_000_000, 1_000_001]
    c = again["model"].policy.state_dict()
    assert all(np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)


def test_bad_arguments_exit_2_and_write_nothing(tmp_path, capsys):
    for bad in (["--rounds", "10"], ["--demo-episodes", "0"], ["--workers", "0"], ["--activation", "gelu"]):
        assert train_main(["dagger", "--out", str(tmp_path), *bad]) == 2, bad
        assert "usage:" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--epochs"):
        dagger_central.train(tiny_args(tmp_path, epochs=0))
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("k", [1, 2])
def test_the_shipped_imitation_agents_have_their_record_and_reach_the_source(k):
    from policies import run_episode
    from policies.learned.names import MODELS_DIR, recommended_agent

    meta = json.loads((MODELS_DIR / f"mi_imitation_K{k}.json").read_text())
    assert meta["algorithm"] == "DAgger" and meta["expert"] == "mi" and meta["num_robots"] == k
    assert meta["command"].startswith("slass train dagger")
    assert meta["selected"]["run"] in meta["selected"]["candidates"]
    assert {"paper", "random"} <= set(meta["evaluation"])
    assert recommended_agent(k) == {"model": f"mi_imitation_K{k}", "project": True, "separation_margin": 1.0}
    policy = make("learned", num_robots=k)
    rec = run_episode(SLASSConfig.paper(k), policy, seed=1)
    assert rec.success and rec.cycles < 500
    if k > 1:
        assert min(rec.min_separation[1:]) >= SLASSConfig.paper(k).d_min


def test_a_resume_with_other_round_settings_is_refused_and_a_fresh_run_starts_afresh(tmp_path):
    first = dagger_central.train(tiny_args(tmp_path, rounds=0))
    rounds = first["run_dir"] / "rounds"
    files = sorted(p.name for p in rounds.iterdir())
    with pytest.raises(ValueError, match=r"--epochs 2 \(now 3\)"):
        dagger_central.train(tiny_args(tmp_path, rounds=1, epochs=3, resume=True))
    assert sorted(p.name for p in rounds.iterdir()) == files  # nothing written
    assert train_main(["dagger", "--num-robots", "1", "--out", str(tmp_path), "--resume", "--epochs", "3"]) == 2
    # without --resume: the earlier rounds are gone, the new run has its own
    (rounds / "data_5.npz").write_bytes(b"stale")
    again = dagger_central.train(tiny_args(tmp_path, rounds=0, epochs=3))
    assert not (rounds / "data_5.npz").exists() and json.loads((rounds / "config.json").read_text())["epochs"] == 3
    assert again["metadata"]["finished_rounds_at_start"] is None


def test_without_evaluation_episodes_the_last_round_ships(tmp_path):
    out = dagger_central.train(tiny_args(tmp_path, n_eval_episodes=0, n_eval_random_source=0))
    meta = out["metadata"]
    assert meta["shipped_checkpoint"] == "final" and out["model_path"].name == "final_model.pt"
    assert meta["reward"] is None and [h["score"] for h in meta["eval_history"]] == [0.0, 0.0]
