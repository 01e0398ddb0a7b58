"""Ready-made entry points for RL libraries that need more than the registered envs.

Each module imports its library only when imported itself (``pip install "slass[benchmarl]"``,
``"slass[rllib]"``); TorchRL and CleanRL-style scripts need nothing from here (``GymEnv``,
``GymWrapper`` and ``PettingZooWrapper`` take the envs as they are, see ``docs/integrations.md``).

* :mod:`slass_env.integrations.benchmarl`: :class:`~slass_env.integrations.benchmarl.SLASSTask`,
  BenchMARL tasks (MAPPO, IPPO, MASAC, ... on the PettingZoo env);
* :mod:`slass_env.integrations.rllib`: env creators that work in RLlib's remote env runners.
"""
