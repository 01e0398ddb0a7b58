"""``policies.make("learned", num_robots=K)``: the shipped agent recommended for K, in every front end."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

import policies  # noqa: E402
from policies.learned.names import MODELS_DIR, recommended_model, shipped_models  # noqa: E402  # noqa: E402
from slass_env import SLASSConfig  # noqa: E402
from slass_lab.experiments.trials import policy_identity  # noqa: E402


def test_every_recommended_agent_is_shipped_and_fits_its_k():
    agents = json.loads((MODELS_DIR / "recommended.json").read_text())["agents"]
    assert set(agents) >= {"1", "2", "3"}
    for k, entry in agents.items():
        name = recommended_model(int(k))
        assert name == (entry["model"] if isinstance(entry, dict) else entry) and name in shipped_models()
        policy = policies.make("learned", num_robots=int(k))
        policy.check(policy.episode_config(SLASSConfig(num_robots=int(k))))  # runs episodes of this K
        assert policy.describe()["path"].endswith(f"{name}.pt")
        if isinstance(entry, dict) and entry.get("project"):
            assert policy.describe()["project"] is True  # the recommended options are applied
        if isinstance(entry, dict) and entry.get("approach"):
            assert policy.describe()["approach"] is True


def test_learned_needs_a_k_that_has_an_agent():
    with pytest.raises(ValueError, match="num_robots"):
        policies.make("learned")
    with pytest.raises(ValueError, match="K = 9"):
        recommended_model(9)


def test_compare_identity_of_learned_is_the_recommended_models_content():
    _, learned = policy_identity("learned", 2)
    _, by_name = policy_identity(f"sb3:{recommended_model(2)}", 2)
    assert json.loads(learned)["options"] == json.loads(by_name)["options"]  # the same model hash


def test_slass_compare_refuses_learned_for_a_k_without_an_agent(tmp_path, capsys):
    from slass_lab.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(["compare", "--policies", "learned", "--robots", "9", "--trials", "1", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert "K = 9" in capsys.readouterr().err
    assert not (tmp_path / "o" / "trials").exists()


def test_slass_compare_runs_learned_trials(tmp_path):
    from slass_lab.cli.main import main

    out = tmp_path / "o"
    code = main(["compare", "--policies", "learned", "--robots", "1,2", "--trials", "2", "--cycles", "15",
                 "--out", str(out), "--no-progress"])  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["meta"]["errors"] == 0
    assert {(c["policy"], c["robots"]) for c in summary["cells"]} == {("learned", 1), ("learned", 2)}
    from policies.learned.names import MODELS_DIR, recommended_model
    from slass_lab.experiments.identity import model_fingerprint

    for cell in summary["cells"]:  # which agent "learned" was: its file and its hash
        name = recommended_model(cell["robots"])
        assert cell["model"] == {"file": str(MODELS_DIR / f"{name}.pt"), "fingerprint": model_fingerprint(name)}
        assert f"`{MODELS_DIR / name}.pt`" in (out / "summary.md").read_text()


def test_sb3_spec_with_the_project_suffix_runs_the_projection(tmp_path, capsys):
    """``sb3:MODEL+project``: the agent with the d_min projection (the shipped agents' margin),
    a policy of its own in a sweep's identity; any other suffix is a usage error."""
    from slass_lab.cli.main import main
    from slass_lab.experiments.learned_report import agent_of
    from slass_lab.experiments.trials import make_policy, model_of, sb3_option

    projected, raw = make_policy("sb3:mi_imitation_K{K}+project", 2), make_policy("sb3:mi_imitation_K{K}", 2)
    assert projected.describe()["project"] is True and projected.separation_margin == 1.0
    assert raw.describe()["project"] is False
    assert model_of("sb3:mi_imitation_K{K}+project", 2) == "mi_imitation_K2"
    assert policy_identity("sb3:mi_imitation_K2+project", 2) != policy_identity("sb3:mi_imitation_K2", 2)
    assert agent_of("sb3:runs/v2/ppo_shared_K3_s1/best_model.pt+project") == ("ppo_shared_K3+project", 1)
    assert agent_of("sb3:runs/v2/ppo_shared_K3_s1/best_model.pt") == ("ppo_shared_K3", 1)
    with pytest.raises(ValueError, match="suffix"):
        sb3_option("mi_imitation_K2+fast")
    with pytest.raises(SystemExit) as e:
        main(["compare", "--policies", "sb3:mi_imitation_K2+fast", "--robots", "2", "--trials", "1",
              "--out", str(tmp_path / "o")])  # fmt: skip
    assert e.value.code == 2
    assert "+project" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_project_suffix_takes_a_margin():
    from slass_lab.experiments.trials import make_policy, sb3_option

    assert sb3_option("mi_imitation_K2+project=2.5") == ("mi_imitation_K2", {"project": True, "separation_margin": 2.5})
    assert make_policy("sb3:mi_imitation_K2+project=0", 2).separation_margin == 0.0
    for bad in ("+project=", "+project=-1", "+project=x", "+project=nan"):
        bad = "mi_imitation_K2" + bad
        with pytest.raises(ValueError, match="suffix|margin"):
            sb3_option(bad)


def test_project_suffix_parsing_keeps_a_plus_inside_a_path_and_the_margin_in_the_identity():
    from slass_lab.experiments.trials import sb3_option

    assert sb3_option("runs/a+b/best_model.pt") == ("runs/a+b/best_model.pt", {})
    assert sb3_option("runs/a+b/best_model.pt+project")[0] == "runs/a+b/best_model.pt"
    from slass_lab.experiments.learned_report import agent_of

    assert agent_of("sb3:runs/a+b/ppo_K2_s1/best_model.pt+project=2") == ("ppo_K2+project=2", 1)
    one = policies.make("sb3", model="mi_imitation_K2", project=True, separation_margin=1.0).describe()
    two = policies.make("sb3", model="mi_imitation_K2", project=True, separation_margin=2.0).describe()
    raw = policies.make("sb3", model="mi_imitation_K2", separation_margin=2.0).describe()
    assert one != two and one["separation_margin"] == 1.0 and raw["separation_margin"] is None


def test_the_shipped_any_k_agent_runs_at_every_team_size():
    """``mi_imitation_any_K``: one network for any K (the neighbours observation), loadable by name."""
    from policies import run_episode

    policy = policies.make("sb3", model="mi_imitation_any_K", project=True)
    assert policy.route == "shared" and policy.requires_agent_observation == "neighbours"
    assert policy.metadata["train_config"]["team_sizes"] == "1,1,2,3,4,5"
    for k in (1, 2, 5):
        config = SLASSConfig(num_robots=k, num_robot_particles=10, num_source_particles=10, max_cycles=8)
        rec = run_episode(config, policy, seed=k)
        assert rec.cycles == 8 or rec.success
        assert np.asarray(rec.true_positions).shape[-2:] == (k, 2)


def test_sb3_suffixes_combine_and_bad_ones_are_refused():
    from slass_lab.experiments.learned_report import agent_of
    from slass_lab.experiments.trials import make_policy, sb3_option

    assert sb3_option("m+approach") == ("m", {"approach": True})
    both = {"project": True, "separation_margin": 2.0, "approach": True}
    assert sb3_option("m+project=2+approach") == ("m", both) == sb3_option("m+approach+project=2")
    assert make_policy("sb3:mi_imitation_K2+project+approach", 2).approach is True
    group = ("ppo_K2+approach+project", 1)  # one group whatever the suffixes' order
    assert agent_of("sb3:runs/v2/ppo_K2_s1/best_model.pt+project+approach") == group
    assert agent_of("sb3:runs/v2/ppo_K2_s1/best_model.pt+approach+project") == group
    for bad in ("m+approach+approach", "m+approach=1", "m+project+project=2", "m+approach+fast"):
        with pytest.raises(ValueError, match="suffix"):
            sb3_option(bad)


def test_the_numpy_suffix_runs_the_network_on_its_numpy_path_and_replays_it():
    """``sb3:MODEL+numpy``: ``kernel=False`` (the evaluations made before the compiled kernel),
    a trial identity of its own, and the NumPy pass's actions, which the kernel's equal only to
    float32 rounding."""
    from policies import Decision
    from slass_env import SLASSConfig
    from slass_env.envs.gym_env import SLASSEnv
    from slass_lab.experiments.trials import make_policy, policy_identity, sb3_option

    assert sb3_option("m+numpy") == ("m", {"kernel": False})
    assert sb3_option("m+project+numpy") == ("m", {"project": True, "separation_margin": 1.0, "kernel": False})
    for bad in ("m+numpy+numpy", "m+numpy=1"):
        with pytest.raises(ValueError, match="suffix"):
            sb3_option(bad)
    numpy_path, kernel = make_policy("sb3:mi_imitation_K2+numpy", 2), make_policy("sb3:mi_imitation_K2", 2)
    assert numpy_path.describe()["kernel"] is False and kernel.describe()["kernel"] is True
    assert policy_identity("sb3:mi_imitation_K2+numpy", 2)[1] != policy_identity("sb3:mi_imitation_K2", 2)[1]
    config = SLASSConfig.paper(2)
    env = SLASSEnv(config=config)
    obs, _ = env.reset(seed=3)
    for policy in (numpy_path, kernel):
        policy.reset(config, seed=3)
    for _ in range(5):
        d = Decision.from_env(env, obs)
        reference = numpy_path._predict(np.asarray(d.observation, dtype=np.float32).reshape(1, -1)).reshape(2, 2)
        a, b = numpy_path.act(d), kernel.act(d)
        np.testing.assert_array_equal(a, np.asarray(reference, dtype=float))  # the NumPy pass itself
        np.testing.assert_allclose(a, b, atol=1e-6)  # the kernel: the same to float32 rounding
        obs, *_ = env.step(a.ravel())
