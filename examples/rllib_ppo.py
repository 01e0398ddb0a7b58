"""PPO from RLlib (new API stack) on SLASS: one centralised agent, then one policy shared by
every robot, each with a remote env runner (``pip install "slass[rllib]"``).

    python examples/rllib_ppo.py            # a few iterations of each, on a local Ray
    python examples/rllib_ppo.py --iterations 50
"""

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig

from slass_env.integrations import rllib as slass_rllib

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--iterations", type=int, default=2, help="training iterations of each algorithm")
args = ap.parse_args()

ENV = {"num_robots": 2, "num_robot_particles": 30, "num_source_particles": 30, "max_cycles": 50}
ray.init(num_cpus=2, include_dashboard=False)


def ppo() -> PPOConfig:
    return (
        PPOConfig()
        .env_runners(num_env_runners=1)  # one remote env runner (a process of its own)
        .training(train_batch_size_per_learner=400, minibatch_size=100, num_epochs=2)
    )


# one agent for the team: the "slass_env:" prefix imports slass_env in the runner
single = ppo().environment(slass_rllib.SINGLE_AGENT_ENV, env_config=ENV).build_algo()
for i in range(args.iterations):
    result = single.train()
    print("single-agent", i, "return", round(result["env_runners"]["episode_return_mean"], 2))
single.stop()

# one agent per robot, all robots on one shared policy
slass_rllib.register()
multi = (
    ppo().environment(slass_rllib.MULTI_AGENT_ENV, env_config=ENV).multi_agent(**slass_rllib.shared_policy())
).build_algo()
for i in range(args.iterations):
    result = multi.train()
    print("multi-agent", i, "return", round(result["env_runners"]["episode_return_mean"], 2))
multi.stop()
ray.shutdown()
