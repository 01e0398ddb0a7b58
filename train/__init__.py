"""RL baselines for SLASS (``slass train``): PPO and SAC on ``SLASS-v0`` (one controller for
all robots), and PPO with one network shared by every robot on the PettingZoo env through
SuperSuit; trained models run as ``policies.make("sb3", model=...)``.

One job per module:

- :mod:`train.cli`: the ``slass train ALGO`` command;
- :mod:`train.ppo_central`, :mod:`train.sac_central`, :mod:`train.ppo_shared`: the scripts;
- :mod:`train.flags`: a dataclass's fields as ``--flags``, range checks;
- :mod:`train.args`: the shared config sections (run, environment, evaluation, network);
  :mod:`train.ppo`: PPO's section and model, shared by both PPO scripts;
- :mod:`train.envs`: the training envs (random sources), their configs and seeds;
- :mod:`train.evaluation`: seeded evaluation sets, progress and evaluation callbacks;
- :mod:`train.record`: the run record (metadata JSON), shipping into ``policies/learned/models``;
- :mod:`train.run`: one run, start to end (seeding, callbacks, saving);
- :mod:`train.features`: the networks' feature extractors.

Importing ``train``, :mod:`train.flags`, :mod:`train.args` or :mod:`train.envs` loads
neither torch nor Stable-Baselines3 (they load when a run starts).
"""
