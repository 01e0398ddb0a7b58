"""SLASS: multi-robot RF simultaneous localization and source seeking.

Pure model (no gymnasium): :class:`SLASSConfig`, :mod:`slass_env.models`,
:class:`RBPF`, :class:`TwoStageFilter`, :class:`World`.
Environments: ``gym.make("SLASS-v0")`` (:class:`SLASSEnv`, centralised) and
:func:`parallel_env` / :func:`env` (PettingZoo, one agent per robot).
"""

from gymnasium.envs.registration import register, registry

from .config import SLASSConfig
from .rbpf import RBPF
from .two_stage import TwoStageFilter
from .world import World

__version__ = "0.1.0"

if "SLASS-v0" not in registry:
    register(id="SLASS-v0", entry_point="slass_env.gym_env:SLASSEnv", max_episode_steps=500)


def __getattr__(name):  # the env adapters import gymnasium/pettingzoo only when asked for
    if name == "SLASSEnv":
        from .gym_env import SLASSEnv

        return SLASSEnv
    if name in ("parallel_env", "env", "SLASSParallelEnv"):
        from . import pz_env

        return getattr(pz_env, name)
    raise AttributeError(f"module 'slass_env' has no attribute {name!r}")


__all__ = ["SLASSConfig", "RBPF", "TwoStageFilter", "World", "SLASSEnv", "parallel_env", "env", "SLASSParallelEnv"]
