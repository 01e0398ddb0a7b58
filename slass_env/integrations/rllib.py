"""SLASS in RLlib (new API stack), in the forms that work in remote env runners.

Single agent: give RLlib the id ``"slass_env:SLASS-v0"``. The ``module:`` prefix makes
Gymnasium import :mod:`slass_env` (which registers the env) in every env-runner process;
plain ``"SLASS-v0"`` is registered only in processes that imported :mod:`slass_env`
themselves, so RLlib's remote runners cannot find it::

    config = PPOConfig().environment("slass_env:SLASS-v0", env_config={"num_robots": 2})

Multi-agent (one agent per robot, PettingZoo's parallel env through RLlib's
``ParallelPettingZooEnv``): :func:`register` registers :data:`MULTI_AGENT_ENV` with Ray
(the creator is pickled to every runner), and :func:`shared_policy` gives the config of one
policy shared by all robots::

    from slass_env.integrations import rllib as slass_rllib
    slass_rllib.register()
    config = (PPOConfig().environment(slass_rllib.MULTI_AGENT_ENV, env_config={"num_robots": 2})
              .multi_agent(**slass_rllib.shared_policy()))

``env_config`` holds :class:`slass_env.SLASSConfig` fields (and, multi-agent,
``reward_sharing``). Needs ``pip install "slass[rllib]"`` (RLlib 2.60 pins gymnasium 1.2.2);
``examples/rllib_ppo.py`` trains both.
"""

from __future__ import annotations

from typing import Any

from ._extras import require

require("ray.rllib", "rllib", "slass_env.integrations.rllib")

from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv  # noqa: E402
from ray.tune.registry import register_env  # noqa: E402

from ..envs.pz_env import parallel_env  # noqa: E402

#: The id :func:`register` gives the multi-agent env.
MULTI_AGENT_ENV = "slass_multi_agent"
#: The id of the single-agent env that works in remote env runners.
SINGLE_AGENT_ENV = "slass_env:SLASS-v0"
#: The module id of the policy shared by every robot (:func:`shared_policy`).
SHARED_POLICY = "shared_robot"


def make_multi_agent_env(env_config: dict[str, Any]) -> ParallelPettingZooEnv:
    """RLlib's multi-agent env of ``slass_env.parallel_env(**env_config)``."""
    return ParallelPettingZooEnv(parallel_env(**dict(env_config)))


def register(name: str = MULTI_AGENT_ENV) -> str:
    """Register :func:`make_multi_agent_env` with Ray under ``name`` (in the driver; the
    runners receive it); returns ``name``."""
    register_env(name, make_multi_agent_env)
    return name


def _to_shared(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    return SHARED_POLICY


def shared_policy() -> dict[str, Any]:
    """Keywords of ``AlgorithmConfig.multi_agent``: one policy for every robot."""
    return {"policies": {SHARED_POLICY}, "policy_mapping_fn": _to_shared}
