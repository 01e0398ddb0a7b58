"""PPO in one file, CleanRL-style, on SLASS's batched vector env (``pip install "slass[rl]"``).

It reads top to bottom: the config, the env, the agent, the rollout, GAE, the update. The
episode statistics come in today's Gymnasium form: ``RecordEpisodeStatistics`` puts
``info["episode"]`` (``r``, ``l``, ``t``) with the mask ``info["_episode"]`` in the step that
ends an episode (no ``final_info`` list of dicts, which older scripts read); with
``SAME_STEP`` autoreset the ended envs' own infos (``is_success``) are in
``info["final_info"]``, masked by ``info["_final_info"]``.

    python examples/cleanrl_ppo.py --total-timesteps 200000 --num-robots 2
"""

import argparse
import dataclasses
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Normal


@dataclass
class Args:
    seed: int = 0
    """seed of the envs, torch and numpy"""
    num_robots: int = 2
    """team size K"""
    num_envs: int = 16
    """envs advanced together by the batched vector env"""
    max_cycles: int = 200
    """episode length limit"""
    total_timesteps: int = 100_000
    """env steps in all (summed over the envs)"""
    num_steps: int = 128
    """steps per env per rollout"""
    learning_rate: float = 3e-4
    """Adam's step size"""
    gamma: float = 0.99
    """discount"""
    gae_lambda: float = 0.95
    """GAE's lambda"""
    num_minibatches: int = 8
    """minibatches per epoch"""
    update_epochs: int = 4
    """epochs over each rollout"""
    clip_coef: float = 0.2
    """PPO's clip"""
    ent_coef: float = 0.0
    """entropy bonus"""
    vf_coef: float = 0.5
    """value loss weight"""
    max_grad_norm: float = 0.5
    """gradient clip"""


def parse_args() -> Args:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        ap.add_argument("--" + f.name.replace("_", "-"), type=f.type, default=f.default)
    return Args(**vars(ap.parse_args()))


def layer(n_in: int, n_out: int, std: float = np.sqrt(2)) -> nn.Linear:
    lin = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.constant_(lin.bias, 0.0)
    return lin


class Agent(nn.Module):
    def __init__(self, n_obs: int, n_act: int):
        super().__init__()
        self.critic = nn.Sequential(layer(n_obs, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, 1, 1.0))
        self.actor_mean = nn.Sequential(layer(n_obs, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, n_act, 0.01))
        self.actor_logstd = nn.Parameter(torch.zeros(1, n_act))

    def get_value(self, x):
        return self.critic(x)

    def get_action_and_value(self, x, action=None):
        mean = self.actor_mean(x)
        dist = Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)


if __name__ == "__main__":
    args = parse_args()
    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = max(1, args.total_timesteps // batch_size)
    torch.set_num_threads(1)  # faster on small CPUs
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)

    # the batched vector env: N envs as arrays; SAME_STEP returns the new episode's obs at once
    envs = gym.make_vec(
        "slass_env:SLASS-v0", num_envs=args.num_envs, vectorization_mode="vector_entry_point",
        autoreset_mode="SameStep", num_robots=args.num_robots, max_cycles=args.max_cycles, source_position="random",
    )  # fmt: skip
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs.action_space.seed(args.seed)
    n_obs, n_act = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    agent = Agent(n_obs, n_act)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    obs = torch.zeros((args.num_steps, args.num_envs, n_obs))
    actions = torch.zeros((args.num_steps, args.num_envs, n_act))
    logprobs, rewards, dones, values = (torch.zeros((args.num_steps, args.num_envs)) for _ in range(4))

    global_step, start = 0, time.time()
    next_obs, _ = envs.reset(seed=args.seed)
    next_obs, next_done = torch.tensor(next_obs), torch.zeros(args.num_envs)
    for iteration in range(1, num_iterations + 1):
        returns_seen, successes = [], []
        for step in range(args.num_steps):
            global_step += args.num_envs
            obs[step], dones[step] = next_obs, next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value.flatten(), action, logprob
            next_obs, reward, terminated, truncated, info = envs.step(np.clip(action.numpy(), -1, 1))
            rewards[step] = torch.tensor(reward, dtype=torch.float32)
            next_obs = torch.tensor(next_obs)
            next_done = torch.tensor(terminated | truncated, dtype=torch.float32)
            if "episode" in info:  # Gymnasium 1.x: arrays over the envs, masked by "_episode"
                returns_seen += list(info["episode"]["r"][info["_episode"]])
            if "final_info" in info:  # the ended envs' own last infos
                successes += list(info["final_info"]["is_success"][info["_final_info"]])

        with torch.no_grad():  # GAE
            next_value = agent.get_value(next_obs).flatten()
            advantages, lastgaelam = torch.zeros_like(rewards), 0
            for t in reversed(range(args.num_steps)):
                nextnonterminal = 1.0 - (next_done if t == args.num_steps - 1 else dones[t + 1])
                nextvalues = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                advantages[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
            returns = advantages + values

        b_obs, b_actions = obs.reshape(-1, n_obs), actions.reshape(-1, n_act)
        b_logprobs, b_adv, b_ret = logprobs.reshape(-1), advantages.reshape(-1), returns.reshape(-1)
        for _epoch in range(args.update_epochs):  # the PPO update
            for mb in np.array_split(np.random.permutation(batch_size), args.num_minibatches):
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                ratio = (newlogprob - b_logprobs[mb]).exp()
                adv = (b_adv[mb] - b_adv[mb].mean()) / (b_adv[mb].std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue.flatten() - b_ret[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

        sps = int(global_step / (time.time() - start))
        ret = f"{np.mean(returns_seen):.2f}" if returns_seen else "-"
        succ = f"{np.mean(successes):.2f}" if successes else "-"
        print(f"iteration {iteration} steps {global_step} SPS {sps} episodes {len(returns_seen)} "
              f"return {ret} success {succ}")  # fmt: skip
    envs.close()
