"""SLASS as a native TorchRL multi-agent env: N episodes x K robots in one batched step.

TorchRL's ``PettingZooWrapper`` steps one PettingZoo env at a time through Python; this env
advances N envs at once on the batched vector env (:class:`slass_env.SLASSVectorEnv`), the way
VMAS does, which makes multi-agent training (BenchMARL's tasks use it) many times faster::

    from slass_env.integrations.torchrl import SLASSMultiAgentEnv
    env = SLASSMultiAgentEnv(num_envs=16, num_robots=2)    # batch_size (16,)
    td = env.rollout(100)                                  # td["next", "robot", "observation"]: (16, 100, 2, 16)

Layout (as ``PettingZooWrapper(slass_env.parallel_env(...), return_state=True)`` gives, with
a leading env axis): the agents ``robot_0 ... robot_{K-1}`` form the group ``"robot"``;
``("robot", "observation")`` (N, K, D) is each robot's observation from the belief
(:class:`slass_env.SLASSParallelEnv`'s table), ``"state"`` (N, D_state) the centralised
observation (:class:`slass_env.SLASSEnv`'s), ``("robot", "action")`` (N, K, 2) the robots'
directions in [-1, 1], ``("robot", "reward")`` (N, K, 1) the team reward (or each robot's, with
``reward_sharing="individual"``), ``done`` / ``terminated`` / ``truncated`` (N, 1) at the root
and (N, K, 1) in the group; ``("robot", "info")`` holds ``is_success``, ``source_error``,
``min_separation`` and ``separation_violations_total`` (N, K) of the env, for logging.

Resets: env i is seeded ``seed + i`` by ``set_seed(seed)`` at the next full reset; a reset with
``"_reset"`` resets only the envs marked (TorchRL's collectors do this for the envs that
ended), each continuing its own seeded stream. The same seed and actions give env i exactly
the episode of a single ``SLASS-v0`` seeded ``seed + i`` (tested). Needs
``pip install "slass[torchrl]"`` (or ``[benchmarl]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._extras import require

require("torchrl", "torchrl", "slass_env.integrations.torchrl")

import torch  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Categorical, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from ..envs.pz_env import REWARD_SHARING  # noqa: E402
from ..envs.vector_env import SLASSVectorEnv  # noqa: E402

GROUP = "robot"
#: the env's info entries copied to every robot's ``("robot", "info")``
INFO_KEYS = ("is_success", "source_error", "min_separation", "separation_violations_total")


class SLASSMultiAgentEnv(EnvBase):
    """N SLASS episodes of K robots each, as one TorchRL env of ``batch_size (N,)``."""

    def __init__(
        self, num_envs: int = 1, reward_sharing: str = "team", device: str | torch.device = "cpu",
        **config_fields: Any,
    ) -> None:  # fmt: skip
        if reward_sharing not in REWARD_SHARING:
            raise ValueError(f"reward_sharing must be one of {REWARD_SHARING}, got {reward_sharing!r}")
        venv = SLASSVectorEnv(num_envs=num_envs, autoreset_mode="Disabled", **config_fields)
        super().__init__(device=device, batch_size=torch.Size([venv.num_envs]))
        self.venv, self.reward_sharing = venv, reward_sharing
        self.config = venv.config
        n, k = venv.num_envs, venv.config.num_robots
        self.agent_names = [f"{GROUP}_{i}" for i in range(k)]
        self.group_map = {GROUP: list(self.agent_names)}
        self._next_seed: int | None = None
        low, high = venv.core.obs_builder.agent_bounds
        glow, ghigh = venv.core.obs_builder.global_bounds

        def box(lo, hi, shape):
            lo, hi = torch.as_tensor(lo, dtype=torch.float32), torch.as_tensor(hi, dtype=torch.float32)
            return Bounded(lo.expand(shape), hi.expand(shape), shape=shape, dtype=torch.float32, device=self.device)

        def flag(shape):
            return Categorical(2, shape=shape, dtype=torch.bool, device=self.device)

        info = Composite(
            {key: Unbounded((n, k), dtype=torch.bool if key == "is_success" else torch.float32, device=self.device)
             for key in INFO_KEYS}, shape=(n, k),
        )  # fmt: skip
        self.observation_spec = Composite(
            {GROUP: Composite(observation=box(low, high, (n, k, len(low))), info=info, shape=(n, k)),
             "state": box(glow, ghigh, (n, len(glow)))}, shape=(n,), device=self.device,
        )  # fmt: skip
        self.action_spec = Composite(
            {GROUP: Composite(action=box(-1.0, 1.0, (n, k, 2)), shape=(n, k))}, shape=(n,), device=self.device
        )
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded((n, k, 1), device=self.device), shape=(n, k))}, shape=(n,),
            device=self.device,
        )  # fmt: skip
        ends = ("done", "terminated", "truncated")
        self.done_spec = Composite(
            {**{key: flag((n, 1)) for key in ends},
             GROUP: Composite({key: flag((n, k, 1)) for key in ends}, shape=(n, k))}, shape=(n,), device=self.device,
        )  # fmt: skip

    # ------------------------------------------------------------------ TorchRL's EnvBase
    def _set_seed(self, seed: int | None) -> None:
        self._next_seed = seed

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        n = self.batch_size[0]
        mask = None
        if tensordict is not None:
            if "_reset" in tensordict.keys():
                mask = tensordict.get("_reset").reshape(n).cpu().numpy()
            elif (GROUP, "_reset") in tensordict.keys(True):
                mask = tensordict.get((GROUP, "_reset")).reshape(n, -1).any(-1).cpu().numpy()
        if self.venv.core.world is None or mask is None or mask.all() or self._next_seed is not None:
            self.venv.reset(seed=self._next_seed)
            self._next_seed = None
        elif mask.any():
            self.venv.reset(options={"reset_mask": mask.astype(bool)})
        zeros = np.zeros(n, dtype=bool)
        return self._output(zeros, zeros)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n, k = self.batch_size[0], self.config.num_robots
        actions = tensordict.get((GROUP, "action")).detach().cpu().numpy().reshape(n, 2 * k)
        _, reward, terminated, truncated, _ = self.venv.step(np.clip(actions, -1.0, 1.0))
        out = self._output(terminated, truncated)
        if self.reward_sharing == "team":
            r = np.repeat(reward[:, None], k, axis=1)
        else:
            r = self.venv.last_robot_rewards
        out.set((GROUP, "reward"), torch.as_tensor(r[..., None], dtype=torch.float32, device=self.device))
        return out

    def _output(self, terminated: np.ndarray, truncated: np.ndarray) -> TensorDict:
        n, k = self.batch_size[0], self.config.num_robots
        core = self.venv.core
        infos = core.infos()
        dev = self.device

        def t(a, dtype=torch.float32):
            return torch.as_tensor(np.asarray(a), dtype=dtype, device=dev)

        term, trunc = t(terminated, torch.bool)[:, None], t(truncated, torch.bool)[:, None]
        done = term | trunc
        group = {
            "observation": t(core.agent_observations()),
            "info": TensorDict(
                {
                    key: t(
                        np.repeat(np.asarray(infos[key])[:, None], k, axis=1),
                        torch.bool if key == "is_success" else torch.float32,
                    )
                    for key in INFO_KEYS
                },
                batch_size=(n, k),
                device=dev,
            ),  # fmt: skip
            "done": done[:, None].expand(n, k, 1).clone(),
            "terminated": term[:, None].expand(n, k, 1).clone(),
            "truncated": trunc[:, None].expand(n, k, 1).clone(),
        }
        return TensorDict(
            {GROUP: TensorDict(group, batch_size=(n, k), device=dev), "state": t(core.centralised_observations()),
             "done": done, "terminated": term, "truncated": trunc}, batch_size=(n,), device=dev,
        )  # fmt: skip
