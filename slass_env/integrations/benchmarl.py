"""SLASS as BenchMARL tasks: MAPPO, IPPO, MASAC, ... with no task class of your own.

The tasks run :class:`slass_env.integrations.torchrl.SLASSMultiAgentEnv`: the PettingZoo
env's agents and observations (one agent per robot, ``robot_0 ... robot_{K-1}`` in one group
``"robot"``), BenchMARL's ``n_envs_per_worker`` episodes advanced as one batch (as VMAS
does, many times faster than ``PettingZooWrapper`` over single envs), with the centralised
observation as the ``state`` that centralised critics (MAPPO, MASAC) read. Continuous
actions only (a direction per robot). The config of a task is a dict of
:class:`slass_env.SLASSConfig` fields, plus ``reward_sharing`` (``"team"`` or
``"individual"``)::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from slass_env.integrations.benchmarl import SLASSTask

    task = SLASSTask.K2.get_task()                       # the defaults of DEFAULTS
    task = SLASSTask.K2.get_task(config={**SLASSTask.K2.default_config(), "max_cycles": 300})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()

Tasks ``K1`` ... ``K6`` (K robots). Their default config (:meth:`SLASSTask.default_config`):
random sources at least 20 m from the starts, the training filter's particle counts
(:data:`TRAIN_PARTICLES`), 500 cycles and SLASS's default team reward (progress and the
success bonus; no separation penalty: add ``"reward_separation": 1.0`` to the config for the
penalty the project's own PPO agents trained with). BenchMARL's
Hydra command line knows only its own tasks: use the Python API above
(``examples/benchmarl_mappo_ippo.py``). Needs ``pip install "slass[benchmarl]"``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from ._extras import require

require("benchmarl", "benchmarl", "slass_env.integrations.benchmarl")

import torch  # noqa: E402
from benchmarl.environments.common import Task, TaskClass  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from torchrl.data import Composite  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from ..envs.pz_env import REWARD_SHARING  # noqa: E402
from ..model.config import SLASSConfig, UnknownFieldError  # noqa: E402
from .torchrl import SLASSMultiAgentEnv  # noqa: E402

#: (robot particles, source particles) of the training filter per K, as ``slass train``'s
TRAIN_PARTICLES = {1: (30, 30), 2: (50, 50), 3: (60, 60), 4: (60, 60), 5: (60, 60), 6: (60, 60)}


class SLASSTaskClass(TaskClass):
    """A BenchMARL task of SLASS: the PettingZoo env of its config, continuous actions."""

    def __init__(self, name: str, config: dict[str, Any]):
        config = dict(config)
        sharing = config.get("reward_sharing", "team")
        if sharing not in REWARD_SHARING:
            raise ValueError(f"reward_sharing must be one of {REWARD_SHARING}, got {sharing!r}")
        fields = {key: v for key, v in config.items() if key != "reward_sharing"}
        unknown = [key for key in fields if key not in SLASSConfig.field_names()]
        if unknown:
            raise UnknownFieldError.of(unknown, SLASSConfig.field_names())
        SLASSConfig.from_kwargs(**fields)  # a bad value is refused here, not in a collector's worker
        super().__init__(name=name, config=config)

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: str | torch.device
    ) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("SLASS has continuous actions only (a direction per robot): use a continuous algorithm")
        config = copy.deepcopy(self.config)

        def make() -> EnvBase:
            env = SLASSMultiAgentEnv(num_envs=num_envs, device=device, **config)
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config.get("max_cycles", SLASSConfig().max_cycles))

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _group_entries(self, env: EnvBase, keep: str) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()  # BenchMARL wants the specs without the env axis
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._group_entries(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "slass"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """Success rate and true separation violations of the episodes that ended in ``batch``."""
        done = batch.get(("next", "robot", "done"))[..., 0, 0]
        if not done.any():
            return {}
        info = batch.get(("next", "robot", "info"))
        return {
            "collection/slass/success": info["is_success"][..., 0][done].float().mean().item(),
            "collection/slass/separation_violations_total": info["separation_violations_total"][..., 0][done]
            .float()
            .mean()
            .item(),
            "collection/slass/source_error": info["source_error"][..., 0][done].float().mean().item(),
        }


class SLASSTask(Task):
    """The SLASS tasks of BenchMARL, one per team size: ``SLASSTask.K2.get_task()``."""

    K1 = None
    K2 = None
    K3 = None
    K4 = None
    K5 = None
    K6 = None

    @staticmethod
    def associated_class() -> type[SLASSTaskClass]:
        return SLASSTaskClass

    @property
    def num_robots(self) -> int:
        return int(self.name[1:])

    def default_config(self) -> dict[str, Any]:
        """Random sources, the training filter, 500 cycles, the team reward."""
        m_r, m_s = TRAIN_PARTICLES[self.num_robots]
        return {
            "num_robots": self.num_robots,
            "num_robot_particles": m_r,
            "num_source_particles": m_s,
            "source_position": "random",
            "max_cycles": 500,
            "reward_sharing": "team",
        }

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        """The task with :meth:`default_config` updated by ``config`` (SLASSConfig fields: a
        partial dict keeps the task's team size and random sources); ``num_robots`` must be K."""
        merged = {**self.default_config(), **(config or {})}
        if merged["num_robots"] != self.num_robots:
            raise ValueError(f"num_robots: task {self.name} has {self.num_robots} robots, got {merged['num_robots']!r}")
        return self.associated_class()(name=self.name, config=merged)

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """As BenchMARL's: ``path`` a YAML of the config; without one, :meth:`default_config`."""
        if path is None:
            return self.get_task()
        return super().get_from_yaml(path)
