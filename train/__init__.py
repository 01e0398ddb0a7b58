"""RL baselines for SLASS (``slass train``): PPO and SAC on ``SLASS-v0`` (one controller for
all robots), and PPO with one network shared by every robot on the PettingZoo env through
SuperSuit. See :mod:`train.common` for the seeding scheme and :mod:`train.cli` for the
command line; trained models run as ``policies.make("sb3", path=...)``.
"""
