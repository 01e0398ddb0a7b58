"""DAgger with one per-robot network (train.dagger_shared): per-robot labels, team sizes, the run."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from helpers import TINY_DAGGER  # noqa: E402

from policies import Decision, make  # noqa: E402
from policies.learned.policy import SB3Policy  # noqa: E402
from slass_env.envs.gym_env import SLASSEnv  # noqa: E402
from slass_env.model.config import SLASSConfig  # noqa: E402
from train import dagger_central, dagger_shared, envs, imitation  # noqa: E402
from train.cli import main as train_main  # noqa: E402

SMALL2 = SLASSConfig(
    num_robots=2, num_robot_particles=20, num_source_particles=20, max_cycles=40, agent_observation="neighbours"
)


def tiny_args(tmp_path, **over):
    return dagger_shared.Args(**{**TINY_DAGGER, "team_sizes": "1,2", "out": str(tmp_path), **over})


# a source near the start, so that one robot stops before the other (and the episode ends)
NEAR = SMALL2.replace(source_position=(22.0, 18.0), max_cycles=150)


def replay(task, learner=None):
    """The rows of a shared episode, by hand: (rows, stopped robot-cycles)."""
    mi = make("mi")
    env = SLASSEnv(config=mi.episode_config(task.config))
    obs, _ = env.reset(seed=task.seed)
    mi.reset(env.config, seed=task.seed)
    if learner is not None:
        learner.reset(env.config, seed=task.seed)
    rows, stopped = [], 0
    while True:
        d = Decision.from_env(env, obs)
        label = np.asarray(mi.act(d), dtype=float)
        action = label if learner is None else np.asarray(learner.act(d), dtype=float)
        for r in range(task.config.num_robots):
            if d.stopped[r]:
                stopped += 1
            else:
                rows.append((np.asarray(d.agent_observations[r], dtype=np.float32), label[r].astype(np.float32)))
        obs, _, term, trunc, _ = env.step(action.ravel())
        if term or trunc:
            return rows, stopped


def test_a_shared_episode_stores_each_moving_robots_observation_with_its_own_mi_direction(tmp_path):
    task = imitation.EpisodeTask(
        config=NEAR, seed=3_000_021, randomize_source=False, paper_source_fraction=0.0, route="shared"
    )
    ep = imitation.labelled_episode(task)
    assert ep.labels.shape == (len(ep.observations), 2) and ep.observations.dtype == np.float32
    # replay by hand: one row per moving robot and cycle, in robot order, MI's row for that robot
    rows, stopped = replay(task)
    assert stopped > 0 and ep.success  # a robot stood still for some cycles: no rows for it
    assert len(rows) == len(ep.labels)
    for (o, y), got_o, got_y in zip(rows, ep.observations, ep.labels, strict=True):
        assert np.array_equal(o, got_o) and np.array_equal(y, got_y)
    # the learner drives (as deployed: projection, slots), MI labels the states it visits
    from policies.learned.format import save_agent

    model = dagger_central.make_model(tiny_args(tmp_path), NEAR, "shared")
    meta = {"num_robots": 2, "train_env_config": {"agent_observation": "neighbours"}}
    path = save_agent(model, tmp_path / "learner.pt", meta, "shared")
    led = imitation.labelled_episode(imitation.EpisodeTask(**{**task.__dict__, "learner": str(path)}))
    learner = make("sb3", model=str(path), **imitation.learner_options("shared", 2))
    rows, _ = replay(task, learner)
    assert len(rows) == len(led.labels) and not np.array_equal(led.observations[-1], ep.observations[-1])
    for (o, y), got_o, got_y in zip(rows, led.observations, led.labels, strict=True):
        assert np.array_equal(o, got_o) and np.array_equal(y, got_y)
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
    bad_lists = (("", "positive"), ("1,x", "integers"), ("2,3", "include --num-robots"), ("0,1", "positive"))
    for bad, match in bad_lists:
        with pytest.raises(ValueError, match=f"--team-sizes: .*{match}"):
            dagger_shared.team_sizes(tiny_args(tmp_path, team_sizes=bad))
        assert train_main(["dagger-shared", "--out", str(tmp_path), "--team-sizes", bad]) == 2, match
    with pytest.raises(ValueError, match="--team-sizes: K = 200: robot_starts"):  # a K the area cannot hold
        dagger_shared.check_args(tiny_args(tmp_path, team_sizes="1,200"))
    assert tiny_args(tmp_path, team_sizes=" 1, 2").team_sizes == "1,2"  # one spelling: a resume compares it
    # without particle counts, each K gets the paper's preset
    preset = tiny_args(tmp_path, num_robot_particles=None, num_source_particles=None)
    configs = dagger_central.episode_configs(envs.train_config(preset), [1, 3], (None, None))
    assert [(c.num_robots, c.num_robot_particles) for c in configs] == [(1, 30), (3, 300)]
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
        d = Decision.from_env(env, obs)
        assert policy.act(d).shape == (k, 2)
        # each robot's row is the one network on that robot's own observation (without the projection)
        raw = SB3Policy(model=str(out["model_path"]))
        rows = [raw._predict(np.asarray(o, dtype=np.float32).reshape(1, -1)).reshape(2) for o in d.agent_observations]
        np.testing.assert_allclose(raw.act(d), np.array(rows, dtype=float), rtol=0, atol=1e-6)
    assert meta["policy_options"]["K >= 2"] == imitation.learner_options("shared", 2)
    # a resume with other team sizes is refused, naming the flag; so is the central script on these rounds
    with pytest.raises(ValueError, match="--team-sizes"):
        dagger_shared.train(tiny_args(tmp_path, team_sizes="1,3", resume=True))
    shared = tiny_args(tmp_path, run_name=run_dir.name, resume=True)
    central = dagger_central.Args(**{f.name: getattr(shared, f.name) for f in dataclasses.fields(dagger_central.Args)})
    with pytest.raises(ValueError, match="--agent-observation 'neighbours' \\(now None\\)"):
        dagger_central.train(central)
    # resumed with other evaluation settings: every team size's sets are evaluated again
    again = dagger_shared.train(tiny_args(tmp_path, n_eval_episodes=2, resume=True))
    result = json.loads((again["run_dir"] / "rounds" / "eval_0.json").read_text())
    assert result["paper"]["episodes"] == result["paper_K2"]["episodes"] == 2
    assert result["random_source_K2"]["episodes"] == 1 and result["fit_loss"] == history[0]["fit_loss"]


def test_evaluate_runs_the_agent_with_the_options_of_each_sets_team_size(tmp_path, monkeypatch):
    from policies.learned import policy as learned_policy
    from train import evaluation

    seen = []

    class Spy(SB3Policy):
        def __init__(self, *args, **kwargs):
            seen.append(kwargs)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(learned_policy, "SB3Policy", Spy)
    model = dagger_central.make_model(tiny_args(tmp_path), SMALL2, "shared")
    one = SMALL2.replace(num_robots=1, num_robot_particles=20, num_source_particles=20)
    sets = [evaluation.EvalSet("two", SMALL2, [1_000_000]), evaluation.EvalSet("one", one, [1_000_000])]
    out = evaluation.evaluate(model, "shared", sets, policy_options=lambda k: imitation.learner_options("shared", k))
    assert [(kw["project"], kw.get("approach", False)) for kw in seen] == [(True, True), (False, False)]
    assert out["two"]["episodes"] == out["one"]["episodes"] == 1


@pytest.mark.slow
def test_shared_collection_gives_the_same_rows_with_any_number_of_workers(tmp_path):
    from policies.learned.format import save_agent

    model = dagger_central.make_model(tiny_args(tmp_path), SMALL2, "shared")
    meta = {"num_robots": 1, "train_env_config": {"agent_observation": "neighbours"}}
    learner = save_agent(model, tmp_path / "l.pt", meta, "shared")
    args = tiny_args(tmp_path, team_sizes="1,2,3", demo_episodes=6, round_episodes=6)
    tasks = dagger_central.round_tasks(args, envs.train_config(args), 1, learner, "shared", [1, 2, 3])
    tasks[:3] = dagger_central.round_tasks(args, envs.train_config(args), 0, None, "shared", [1, 2, 3])[:3]
    one, two = imitation.collect(tasks, 1), imitation.collect(tasks, 2)
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.observations, b.observations) and np.array_equal(a.labels, b.labels)
        assert a.success == b.success


def test_the_shipped_shared_imitation_agent_has_its_record_and_reaches_the_source_at_k_4():
    from policies import run_episode
    from policies.learned.names import MODELS_DIR, recommended_agent

    meta = json.loads((MODELS_DIR / "mi_imitation_any_K.json").read_text())
    assert meta["algorithm"] == "DAgger" and meta["route"] == "shared" and meta["expert"] == "mi"
    assert meta["command"].startswith("slass train dagger-shared") and meta["team_sizes"] == [1, 1, 2, 3, 4, 5]
    assert meta["selected"]["run"] in meta["selected"]["candidates"]
    assert set(meta["evaluation"]["paper"]["by_K"]) == {"1", "2", "3", "4", "5", "6"}
    for k in (4, 5):
        assert recommended_agent(k) == {
            "model": "mi_imitation_any_K",
            "project": True,
            "separation_margin": 1.0,
            "approach": True,
        }
    policy = make("learned", num_robots=4)
    assert policy.route == "shared" and policy.approach and policy.project
    # every decision as the env receives it, with the estimates and stop flags it was made on
    # (run_episode resets the policy after an untimed first decision: a reset starts the log)
    decisions, act, reset = [], policy.act, policy.reset

    def logged_act(d):
        out = np.asarray(act(d), dtype=float)
        decisions.append((np.array(d.robot_estimate[0], dtype=float), np.array(d.stopped, dtype=bool), out))
        return out

    def logged_reset(*args, **kwargs):
        decisions.clear()
        return reset(*args, **kwargs)

    policy.act, policy.reset = logged_act, logged_reset
    config = SLASSConfig.paper(3).replace(num_robots=4, robot_starts=None)
    rec = run_episode(config, policy, seed=1)
    assert rec.success and len(decisions) == rec.cycles
    # what the d_min projection (eq. 12) guarantees: every pair of *planned* positions (the
    # robots' estimates plus step_length times the unit-or-zero actions; stopped robots stay)
    # at least d_min apart, every cycle. Recomputed here from the actions, not only the
    # policy's own flag; 1e-9 m of slack for controls / step_length * step_length's rounding.
    # The true separation is not bounded per episode: it is the planned one less the
    # localisation errors (here up to 4.5 m: the robots truly come within 1.45 m on 12
    # cycles), and docs/learned-agents.md's figure for this agent at K = 4 (1.03 cycles < d_min per trial,
    # paper source) is a mean over 300 trials, not a bound on one.
    assert all(rec.planned_feasible)
    k1, k2 = np.triu_indices(4, 1)
    for estimates, stopped, actions in decisions:
        norms = np.linalg.norm(actions, axis=1)
        assert np.all((np.abs(norms - 1.0) < 1e-12) | (norms == 0.0)) and not np.any(norms[stopped])
        planned = estimates + config.step_length * actions
        assert np.min(np.hypot(*(planned[k1] - planned[k2]).T)) >= config.d_min - 1e-9


def test_the_campaigns_shared_imitation_runs_are_the_shipped_agents():
    from pathlib import Path

    from policies.learned.names import MODELS_DIR
    from train import campaign
    from train.flags import parse_args

    meta = json.loads((MODELS_DIR / "mi_imitation_any_K.json").read_text())
    runs = [r for r in campaign.PLAN if isinstance(r, campaign.DaggerSharedRun)]
    assert sorted(r.seed for r in runs) == [0, 1, 2] and set(meta["selected"]["candidates"]) == {r.name for r in runs}
    run = next(r for r in runs if r.name == meta["selected"]["run"])
    planned = parse_args(dagger_shared.Args, run.argv(Path("runs"))[1:], "x", check=dagger_shared.check_args)
    shipped = parse_args(dagger_shared.Args, meta["argv"], "x")
    assert dagger_central._round_settings(shipped) == dagger_central._round_settings(planned)
