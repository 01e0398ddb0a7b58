"""DAgger with one per-robot network (train.dagger_shared): per-robot labels, team sizes, the run."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from policies import Decision, make  # noqa: E402
from policies.sb3_policy import SB3Policy  # noqa: E402
from slass_env.envs.gym_env import SLASSEnv  # noqa: E402
from slass_env.model.config import SLASSConfig  # noqa: E402
from train import dagger_central, dagger_shared, envs, imitation  # noqa: E402
from train.cli import main as train_main  # noqa: E402

SMALL2 = SLASSConfig(
    num_robots=2, num_robot_particles=20, num_source_particles=20, max_cycles=40, agent_observation="neighbours"
)


def tiny_args(tmp_path, **over):
    fields = dict(
        num_robots=1,
        team_sizes="1,2",
        num_robot_particles=20,
        num_source_particles=20,
        max_cycles=40,
        eval_num_robot_particles=20,
        eval_num_source_particles=20,
        n_eval_episodes=1,
        n_eval_random_source=1,
        demo_episodes=2,
        rounds=1,
        round_episodes=2,
        epochs=2,
        workers=1,
        net_arch=(16, 16),
        progress=False,
        out=str(tmp_path),
    )
    fields.update(over)
    return dagger_shared.Args(**fields)


def test_a_shared_episode_stores_each_moving_robots_observation_with_its_own_mi_direction():
    task = imitation.EpisodeTask(
        config=SMALL2, seed=3_000_021, randomize_source=True, paper_source_fraction=0.0, route="shared"
    )
    ep = imitation.labelled_episode(task)
    assert ep.labels.shape == (len(ep.observations), 2) and ep.observations.dtype == np.float32
    # replay by hand: one row per moving robot and cycle, robot order, MI's row for that robot
    mi = make("mi")
    env = envs.RandomSourceEnv(mi.episode_config(SMALL2), 0.0)
    obs, _ = env.reset(seed=task.seed)
    mi.reset(env.unwrapped.config, seed=task.seed)
    rows, stopped_rows = 0, 0
    while True:
        d = Decision.from_env(env.unwrapped, obs)
        action = np.asarray(mi.act(d), dtype=float)
        for r in range(2):
            if d.stopped[r]:
                stopped_rows += 1
                continue
            assert np.array_equal(ep.observations[rows], d.agent_observations[r])
            assert np.array_equal(ep.labels[rows], action[r].astype(np.float32))
            rows += 1
        obs, _, term, trunc, _ = env.step(action.ravel())
        if term or trunc:
            break
    assert rows == len(ep.labels)
    with pytest.raises(ValueError, match="route"):
        imitation.EpisodeTask(config=SMALL2, seed=1, randomize_source=False, paper_source_fraction=0.0, route="x")


def test_learners_drive_as_deployed():
    assert imitation.learner_options("central", 1) == {"project": False, "separation_margin": 1.0}
    assert imitation.learner_options("central", 3) == {"project": True, "separation_margin": 1.0}
    assert imitation.learner_options("shared", 1) == {"project": False, "separation_margin": 1.0}
    assert imitation.learner_options("shared", 2) == {"project": True, "separation_margin": 1.0, "approach": True}


def test_team_sizes_take_turns_and_keep_the_training_filter(tmp_path):
    args = tiny_args(tmp_path, team_sizes="1,1,3", demo_episodes=6)
    assert dagger_shared.team_sizes(args) == [1, 1, 3]
    config = envs.train_config(args)
    tasks = dagger_central.round_tasks(args, config, 0, None, "shared", dagger_shared.team_sizes(args))
    assert [t.config.num_robots for t in tasks] == [1, 1, 3, 1, 1, 3]
    assert {(t.config.num_robot_particles, t.config.num_source_particles) for t in tasks} == {(20, 20)}
    assert {t.config.agent_observation for t in tasks} == {"neighbours"} and {t.route for t in tasks} == {"shared"}
    for bad, match in (("", "positive"), ("1,x", "integers"), ("2,3", "--num-robots"), ("0,1", "positive")):
        with pytest.raises(ValueError, match="team_sizes"):
            dagger_shared.team_sizes(tiny_args(tmp_path, team_sizes=bad))
        assert train_main(["dagger-shared", "--out", str(tmp_path), "--team-sizes", bad]) == 2, match
    assert not list(tmp_path.iterdir())  # refused before any write


def test_a_shared_run_evaluates_every_team_size_and_its_agent_runs_any_k(tmp_path):
    out = dagger_shared.train(tiny_args(tmp_path))
    run_dir = out["run_dir"]
    assert run_dir.name == "dagger_shared_K1_s0"
    meta = json.loads((run_dir / "metadata.json").read_text())
    assert meta["route"] == "shared" and meta["team_sizes"] == [1, 2] and meta["expert"] == "mi"
    assert meta["train_env_config"]["agent_observation"] == "neighbours"
    history = meta["eval_history"]
    assert [h["driver"] for h in history] == ["mi", "network"]
    assert {"paper", "random_source", "paper_K2", "random_source_K2"} <= set(history[0])
    options = history[0]["eval_seeds"]["policy_options"]  # evaluated as deployed: projection and slots at K = 2
    assert options["paper_K2"] == imitation.learner_options("shared", 2) and options["paper"]["project"] is False
    # the data: per-robot rows (2 values a label), of both team sizes' episodes
    with np.load(run_dir / "rounds" / "data_0.npz") as z:
        assert z["labels"].shape[1] == 2 and list(z["seeds"]) == [imitation.episode_seed(0, 0, e) for e in range(2)]
        assert z["observations"].shape[1] == SB3Policy(model=str(out["model_path"])).obs_shape[0]
    assert meta["total_timesteps"] == sum(len(np.load(run_dir / "rounds" / f"data_{r}.npz")["labels"]) for r in (0, 1))
    # one set of weights for teams it saw and one it never did
    for k in (1, 2, 4):
        policy = SB3Policy(model=str(out["model_path"]), project=k > 1)
        config = policy.episode_config(SLASSConfig(num_robots=k, num_robot_particles=20, num_source_particles=20))
        env = SLASSEnv(config=config)
        obs, _ = env.reset(seed=0)
        assert policy.act(Decision.from_env(env, obs)).shape == (k, 2)
    # a resume with other team sizes is refused, naming the flag
    with pytest.raises(ValueError, match="--team-sizes"):
        dagger_shared.train(tiny_args(tmp_path, team_sizes="1,3", resume=True))


def test_evaluate_runs_the_agent_with_the_options_of_each_sets_team_size(tmp_path, monkeypatch):
    from policies import sb3_policy
    from train import evaluation

    seen = []

    class Spy(sb3_policy.SB3Policy):
        def __init__(self, *args, **kwargs):
            seen.append(kwargs)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(sb3_policy, "SB3Policy", Spy)
    model = dagger_central.make_model(tiny_args(tmp_path), SMALL2, "shared")
    one = SMALL2.replace(num_robots=1, num_robot_particles=20, num_source_particles=20)
    sets = [evaluation.EvalSet("two", SMALL2, [1_000_000]), evaluation.EvalSet("one", one, [1_000_000])]
    out = evaluation.evaluate(model, "shared", sets, policy_options=lambda k: imitation.learner_options("shared", k))
    assert [(kw["project"], kw.get("approach", False)) for kw in seen] == [(True, True), (False, False)]
    assert out["two"]["episodes"] == out["one"]["episodes"] == 1
