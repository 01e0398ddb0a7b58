"""The SB3 VecEnvs over the batched env (train/sb3_vec_env.py): SB3's conventions, the same
episodes as DummyVecEnv of single envs, PPO and SAC train on them reproducibly, and the
shared-parameter agents view."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor  # noqa: E402

import slass_env  # noqa: E402
from slass_env import SLASSConfig, SLASSEnv  # noqa: E402
from train.envs import RandomSourceEnv  # noqa: E402
from train.sb3_vec_env import mixed_source_hook, sb3_agents_vec_env, sb3_vec_env  # noqa: E402

torch.set_num_threads(1)
CFG = SLASSConfig(num_robots=2, num_robot_particles=10, num_source_particles=8, max_cycles=9)


def test_importing_train_does_not_import_sb3():
    code = "import sys, train, train.sb3_vec_env; assert 'stable_baselines3' not in sys.modules, 'imported SB3'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_same_episodes_as_dummy_vec_env_of_single_envs():
    n = 3
    batched = sb3_vec_env(n, CFG)
    dummy = DummyVecEnv([lambda: SLASSEnv(config=CFG) for _ in range(n)])
    assert isinstance(batched, VecEnv)
    assert batched.observation_space == dummy.observation_space and batched.action_space == dummy.action_space
    batched.seed(11)
    dummy.seed(11)
    np.testing.assert_array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(25):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        ob, rb, db, ib = batched.step(a)
        od, rd, dd, id_ = dummy.step(a)
        np.testing.assert_array_equal(ob, od)
        np.testing.assert_array_equal(rb, rd)
        np.testing.assert_array_equal(db, dd)
        for x, y in zip(ib, id_):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
            assert x["cycle"] == y["cycle"] and x.get("is_success") == y.get("is_success")
            np.testing.assert_array_equal(x["distances"], y["distances"])
            if "terminal_observation" in y:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
                ends += 1
    assert ends >= n  # every env went through an autoreset


def test_mixed_source_hook_gives_the_training_wrappers_episodes():
    n = 2
    batched = sb3_vec_env(n, CFG, options_hook=mixed_source_hook(n, 0.25))
    dummy = DummyVecEnv([lambda: RandomSourceEnv(CFG, 0.25) for _ in range(n)])
    batched.seed(5)
    dummy.seed(5)
    np.testing.assert_array_equal(batched.reset(), dummy.reset())
    for _ in range(20):
        a = np.zeros((n, 4), np.float32)
        ob, _, _, ib = batched.step(a)
        od, _, _, id_ = dummy.step(a)
        np.testing.assert_array_equal(ob, od)
        for x, y in zip(ib, id_):
            np.testing.assert_array_equal(x["source_position"], y["source_position"])


def weights(model) -> np.ndarray:
    return torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().numpy().copy()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_ppo_and_sac_train_on_the_batched_env_same_seed_same_weights(algo):
    def train():
        venv = VecMonitor(sb3_vec_env(4, CFG))
        if algo == "ppo":
            model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=3, device="cpu")
        else:
            model = SAC("MlpPolicy", venv, learning_starts=40, batch_size=32, train_freq=4, seed=3, device="cpu")
        model.learn(256)
        return weights(model)

    a, b = train(), train()
    assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)


def test_agents_view_matches_the_pettingzoo_env_and_trains():
    n, k = 2, 2
    venv = sb3_agents_vec_env(n, CFG, reward_sharing="individual")
    assert venv.num_envs == n * k and venv.action_space.shape == (2,)
    venv.seed(7)
    obs = venv.reset()
    par = slass_env.parallel_env(config=CFG, reward_sharing="individual")
    p_obs, _ = par.reset(seed=8)  # env 1 is seeded 7 + 1
    for r, name in enumerate(par.possible_agents):
        np.testing.assert_array_equal(obs[k + r], p_obs[name])
    rng = np.random.default_rng(1)
    for _ in range(12):
        a = rng.uniform(-1, 1, (n * k, 2)).astype(np.float32)
        obs, rew, done, infos = venv.step(a)
        p_obs, p_rew, p_term, p_trunc, p_inf = par.step({name: a[k + r] for r, name in enumerate(par.possible_agents)})
        for r, name in enumerate(par.possible_agents):
            assert rew[k + r] == np.float32(p_rew[name])
            assert infos[k + r]["distance"] == p_inf[name]["distance"]
            if done[k + r]:
                np.testing.assert_array_equal(infos[k + r]["terminal_observation"], p_obs[name])
            else:
                np.testing.assert_array_equal(obs[k + r], p_obs[name])
        if done[k]:
            p_obs, _ = par.reset()
            np.testing.assert_array_equal(obs[k : 2 * k], np.stack([p_obs[a] for a in par.possible_agents]))
    model = PPO("MlpPolicy", VecMonitor(venv), n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    before = {name: w.detach().clone() for name, w in model.policy.state_dict().items()}
    model.learn(128)
    assert model.num_timesteps >= 128  # 32 steps x 4 agent rows a rollout
    after = model.policy.state_dict()
    assert any(not np.array_equal(before[name].numpy(), after[name].numpy()) for name in before)  # it learned
