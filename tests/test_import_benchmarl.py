"""A BenchMARL actor becomes a SLASS agent that acts as the actor does (tanh of its loc half)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import policies
import slass_env
from slass_lab.experiments import benchmarl_campaign, import_benchmarl


def fake_run(tmp_path, k=2, hidden=32, seed=0):
    run = tmp_path / f"mappo_K{k}_s{seed}"
    run.mkdir()
    d = slass_env.parallel_env(num_robots=k).observation_space("robot_0").shape[0]
    g = torch.Generator().manual_seed(seed)
    sizes = [(hidden, d), (hidden, hidden), (4, hidden)]
    layers = {}
    for i, (o, n) in zip((0, 2, 4), sizes):
        layers[f"{i}.weight"] = torch.randn(o, n, generator=g) * 0.5
        layers[f"{i}.bias"] = torch.randn(o, generator=g) * 0.1
    torch.save(layers, run / "actor.pt")
    (run / "actor.json").write_text(json.dumps({"algorithm": "MAPPO", "num_robots": k, "seed": seed, "frames": 10}))
    return run, layers


def test_an_imported_actor_decides_as_the_benchmarl_actor(tmp_path):
    run, layers = fake_run(tmp_path)
    path = import_benchmarl.import_run(run)
    policy = policies.make("sb3", model=str(path))
    env = slass_env.parallel_env(num_robots=2)
    obs, _ = env.reset(seed=3)
    x = torch.as_tensor(np.stack(list(obs.values())))
    h = torch.tanh(x @ layers["0.weight"].T + layers["0.bias"])
    h = torch.tanh(h @ layers["2.weight"].T + layers["2.bias"])
    expected = torch.tanh((h @ layers["4.weight"].T + layers["4.bias"])[:, :2]).numpy()
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["agent"]["route"] == "shared" and meta["agent"]["algorithm"] == "SAC"
    from policies.base import Decision  # the policy's own decision from the env's belief

    cfg = slass_env.SLASSConfig(num_robots=2)
    single = slass_env.SLASSEnv(config=policy.episode_config(cfg))
    o, _ = single.reset(seed=3)
    directions = np.asarray(policy.act(Decision.from_env(single, o)))
    got = directions.reshape(2, 2)
    # the policy normalises directions to unit steps: compare headings
    np.testing.assert_allclose(got / np.linalg.norm(got, axis=1, keepdims=True),
                               expected / np.linalg.norm(expected, axis=1, keepdims=True), atol=1e-5)  # fmt: skip


def test_the_campaign_refuses_bad_arguments_before_training(capsys):
    for argv in (["--algorithms", "ppo"], ["--robots", "0"], ["--seeds", "1,1"], ["--frames", "0"]):
        with pytest.raises(SystemExit) as e:
            benchmarl_campaign.main(argv)
        assert e.value.code == 2, argv
    assert "usage:" in capsys.readouterr().err


def test_import_refuses_a_folder_without_finished_runs(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        import_benchmarl.main([str(tmp_path)])
    assert e.value.code == 2 and "no finished run" in capsys.readouterr().err
