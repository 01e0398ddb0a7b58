"""SLASS: multi-robot RF simultaneous localization and source seeking.

The package is built in floors, each importing only the floors below it (the rest of the
project stands on them: ``policies``, then ``experiments`` / ``train`` / ``benchmarks``,
then the ``slass`` command in ``slass_cli``):

0. :mod:`slass_env.model`: :class:`SLASSConfig`, the range and motion models, the
   :class:`Scenario` of an episode, the ground-truth :class:`World` (pure numpy);
1. :mod:`slass_env.belief`: the :class:`Belief` interface, :class:`RBPF`,
   :class:`TwoStageFilter`, their registry and the readable reference filter;
2. :mod:`slass_env.task`: :class:`SLASSCore` (one episode: world + belief + rewards) and
   the observations built from the belief;
3. :mod:`slass_env.envs`: ``gym.make("SLASS-v0")`` (:class:`SLASSEnv`, centralised),
   ``gym.make_vec("SLASS-v0", num_envs=N)`` (:class:`SLASSVectorEnv`, N envs as batched
   arrays) and :func:`parallel_env` / :func:`env` (PettingZoo, one agent per robot).
"""

from typing import Any

from gymnasium.envs.registration import register, registry

from ._version import __version__
from .belief import RBPF, Belief, TwoStageFilter, make_belief, register_belief
from .model import RangeModel, Scenario, SLASSConfig, World
from .model.calibration import calibrate_range_model

if "SLASS-v0" not in registry:
    # no TimeLimit: the env truncates at its config's max_cycles itself
    register(
        id="SLASS-v0",
        entry_point="slass_env.envs.gym_env:SLASSEnv",
        vector_entry_point="slass_env.envs.vector_env:SLASSVectorEnv",
    )


def __getattr__(name: str) -> Any:  # the env adapters import gymnasium/pettingzoo only when asked for
    if name == "SLASSEnv":
        from .envs.gym_env import SLASSEnv

        return SLASSEnv
    if name == "SLASSVectorEnv":
        from .envs.vector_env import SLASSVectorEnv

        return SLASSVectorEnv
    if name in ("parallel_env", "env", "SLASSParallelEnv"):
        from .envs import pz_env

        return getattr(pz_env, name)
    raise AttributeError(f"module 'slass_env' has no attribute {name!r}")


__all__ = [
    "__version__",
    "Belief",
    "RBPF",
    "RangeModel",
    "SLASSConfig",
    "SLASSEnv",
    "SLASSParallelEnv",
    "SLASSVectorEnv",
    "Scenario",
    "TwoStageFilter",
    "World",
    "calibrate_range_model",
    "env",
    "make_belief",
    "parallel_env",
    "register_belief",
]
