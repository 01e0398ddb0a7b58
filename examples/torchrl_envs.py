"""SLASS in TorchRL, with no wrapper of your own (``pip install "slass[torchrl]"``).

Three routes: the single env through ``GymEnv``, the PettingZoo parallel env through
``PettingZooWrapper`` (one agent per robot, the centralised observation as ``state``), and
the batched vector env through ``GymWrapper`` (TorchRL takes Gymnasium's ``SAME_STEP`` or
``DISABLED`` autoreset, not the default ``NEXT_STEP``), then a collector over episode ends.
Every info entry becomes a tensor (``("next", "is_success")``, ``("next", "source_error")``, ...).

    python examples/torchrl_envs.py
"""

import gymnasium as gym
import torch
from torchrl.collectors import Collector
from torchrl.envs import GymEnv, GymWrapper, PettingZooWrapper, default_info_dict_reader
from torchrl.envs.utils import check_env_specs

import slass_env

torch.set_num_threads(1)  # faster on small CPUs
SMALL = dict(num_robots=2, num_robot_particles=30, num_source_particles=30, max_cycles=20)

# 1. the single env: "slass_env:SLASS-v0" imports slass_env (and registers the env) by itself
env = GymEnv("slass_env:SLASS-v0", **SMALL)
env.set_info_dict_reader(default_info_dict_reader())  # a single env's info is read when asked (here: every key)
check_env_specs(env)
rollout = env.rollout(30, break_when_any_done=False)
print("GymEnv", rollout["next", "observation"].shape, "episode ends:", int(rollout["next", "done"].sum()),
      "source error at the end:", rollout["next", "source_error"][-1].item())  # fmt: skip

# 2. one agent per robot; agents robot_0, robot_1 form the group "robot"
marl = PettingZooWrapper(slass_env.parallel_env(**SMALL), return_state=True, use_mask=False)
check_env_specs(marl)
rollout = marl.rollout(30, break_when_any_done=False)
print("PettingZooWrapper", rollout["next", "robot", "observation"].shape, rollout["next", "state"].shape)

# 3. N envs advanced as batched arrays, autoreset in the same step
venv = gym.make_vec(
    "slass_env:SLASS-v0", num_envs=4, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", **SMALL
)
batched = GymWrapper(venv)
check_env_specs(batched)
collector = Collector(batched, policy=None, frames_per_batch=160, total_frames=480)  # random actions
for batch in collector:
    done = batch["next", "done"].squeeze(-1)
    print("collector", tuple(batch.shape), "episodes ended:", int(done.sum()),
          "success rate:", batch["next", "is_success"][done].float().mean().item())  # fmt: skip
collector.shutdown()
