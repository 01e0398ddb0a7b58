"""TorchRL takes the envs as they are: GymEnv, PettingZooWrapper, GymWrapper on the vector env."""

from __future__ import annotations

import runpy
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import GymEnv, GymWrapper, PettingZooWrapper, default_info_dict_reader
from torchrl.envs.utils import check_env_specs

import slass_env

SMALL = dict(num_robots=2, num_robot_particles=12, num_source_particles=10, max_cycles=6)
ROOT = Path(__file__).resolve().parents[2]


def test_gymenv_builds_through_its_frameskip_probe_and_rolls_over_episode_ends():
    env = GymEnv("slass_env:SLASS-v0", **SMALL)  # TorchRL passes frameskip and drops it on our TypeError
    env.set_info_dict_reader(default_info_dict_reader())  # TorchRL reads a single env's info when asked: all keys
    check_env_specs(env)
    env.set_seed(3)
    td = env.rollout(15, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1)
    assert int(done.sum()) == 2  # two time limits of 6 cycles in 15 steps
    assert td["next", "cycle"][done].tolist() == [6, 6]
    assert td["next", "filter_gated_source"].shape == (15, 2)
    assert td["next", "is_success"].dtype == torch.bool and not td["next", "is_success"].any()


def test_pettingzoo_wrapper_stacks_every_agents_info_over_episode_ends():
    env = PettingZooWrapper(slass_env.parallel_env(**SMALL), return_state=True, use_mask=False)
    check_env_specs(env)
    td = env.rollout(14, break_when_any_done=False)
    info = td["next", "robot", "info"]
    assert td["next", "robot", "observation"].shape == (14, 2, env.observation_spec["robot", "observation"].shape[-1])
    assert td["next", "state"].shape[0] == 14
    done = td["next", "done"].squeeze(-1)
    assert int(done.sum()) == 2 and info["cycle"][done][:, 0].tolist() == [6, 6]
    assert {"is_success", "distance", "filter_gated_robot"} <= set(info.keys())


@pytest.mark.parametrize("mode", ["SameStep", "Disabled"])
def test_gymwrapper_on_the_vector_env_equals_the_single_envs(mode):
    """TorchRL's rollout of the batched env: the same observations and rewards as Gymnasium's
    SyncVectorEnv of single envs given the same actions, across episode ends."""
    n = 3
    kw = dict(num_envs=n, autoreset_mode=mode, **SMALL)
    env = GymWrapper(gym.make_vec("slass_env:SLASS-v0", vectorization_mode="vector_entry_point", **kw))
    check_env_specs(env)
    env.set_seed(5)  # env i seeded 5 + i
    td = env.rollout(14, break_when_any_done=False)
    sync = gym.make_vec(
        "slass_env:SLASS-v0", num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **SMALL
    )
    sync.reset(seed=5)  # set_seed resets with the seed, then rollout resets again
    obs, _ = sync.reset()
    np.testing.assert_allclose(td["observation"][:, 0].numpy(), obs)
    for t in range(14):
        a = td["action"][:, t].numpy()
        obs, reward, term, trunc, info = sync.step(a)
        done = term | trunc
        nxt = td["next", "observation"][:, t].numpy()
        if mode == "SameStep":  # the final observation of an ended env, the new one next
            final = np.stack([info["final_obs"][i] if done[i] else obs[i] for i in range(n)])
            np.testing.assert_allclose(nxt, final)
            if done.all():  # TorchRL then resets the whole batch itself (its reset() of every env)
                obs, _ = sync.reset()
        else:
            np.testing.assert_allclose(nxt, obs)
            if done.any():
                obs, _ = sync.reset(options={"reset_mask": done})
        np.testing.assert_allclose(td["next", "reward"][:, t, 0].numpy(), reward, rtol=1e-6)
        np.testing.assert_array_equal(td["next", "done"][:, t, 0].numpy(), done)
    assert td["next", "done"].sum() == 2 * n


def test_a_collector_runs_over_episode_ends_of_the_vector_env():
    venv = gym.make_vec(
        "slass_env:SLASS-v0", num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", **SMALL
    )
    collector = Collector(GymWrapper(venv), policy=None, frames_per_batch=20, total_frames=60)
    ends = 0
    for batch in collector:
        assert batch.shape == (2, 10)
        ends += int(batch["next", "done"].sum())
        assert batch["next", "cycle"].max() <= 6
    collector.shutdown()
    assert ends == 10  # 30 steps per env, an episode of 6 cycles each


def test_the_documented_example_runs_as_written(capsys):
    runpy.run_path(str(ROOT / "examples" / "torchrl_envs.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "GymEnv" in out and "PettingZooWrapper" in out and out.count("collector") == 3


def test_the_native_multi_agent_env_equals_single_pettingzoo_envs():
    """SLASSMultiAgentEnv (N envs in one batched step): env i is the PettingZoo env seeded
    seed + i, given the same actions, across episode ends and TorchRL's partial resets."""
    from slass_env.integrations.torchrl import SLASSMultiAgentEnv

    n, steps = 3, 14
    env = SLASSMultiAgentEnv(num_envs=n, **SMALL)
    check_env_specs(env)
    env.set_seed(7)
    td = env.rollout(steps, break_when_any_done=False)
    assert td.batch_size == (n, steps) and td["next", "robot", "observation"].shape[-2] == 2
    for i in range(n):
        pz = slass_env.parallel_env(**SMALL)
        obs, _ = pz.reset(seed=7 + i)
        for t in range(steps):
            np.testing.assert_array_equal(td["robot", "observation"][i, t].numpy(), np.stack(list(obs.values())))
            np.testing.assert_array_equal(td["state"][i, t].numpy(), pz.state())
            a = td["robot", "action"][i, t].numpy()
            obs, rew, term, trunc, infos = pz.step({f"robot_{j}": a[j] for j in range(2)})
            np.testing.assert_array_equal(
                td["next", "robot", "observation"][i, t].numpy(), np.stack(list(obs.values()))
            )
            np.testing.assert_allclose(td["next", "robot", "reward"][i, t, :, 0].numpy(), list(rew.values()), rtol=1e-6)
            done = term["robot_0"] or trunc["robot_0"]
            assert bool(td["next", "done"][i, t]) == done
            assert bool(td["next", "robot", "info", "is_success"][i, t, 0]) == bool(infos["robot_0"]["is_success"])
            if done:
                obs, _ = pz.reset()
    assert int(td["next", "done"].sum()) == 2 * n


def test_the_native_multi_agent_env_refuses_bad_arguments():
    from slass_env.integrations.torchrl import SLASSMultiAgentEnv

    with pytest.raises(TypeError, match="unexpected keyword argument 'robots'"):
        SLASSMultiAgentEnv(num_envs=2, robots=2)
    with pytest.raises(ValueError, match="reward_sharing"):
        SLASSMultiAgentEnv(num_envs=2, reward_sharing="selfish")
