"""Learned agents as policies, by job.

- :mod:`.policy`: :class:`SB3Policy`, a trained agent acting through :class:`policies.base.Policy`;
- :mod:`.names`: the shipped agents (``models/``) and the one recommended for each K;
- :mod:`.format`: the safe agent file format (weights + JSON; loading runs no code);
- :mod:`.reference`: the network's deterministic action in NumPy (the kernel's reference);
- :mod:`.kernel`: the same network as one numba kernel, with the d_min projection's usual case.

Nothing here imports torch or Stable-Baselines3 until an agent is loaded.
"""
