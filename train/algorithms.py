"""The algorithms of ``slass train`` (name -> training script) and one run of a script by its
command line, as an exit code (:func:`run`): what ``slass train ALGO FLAGS`` and the jobs of a
campaign (:mod:`train.sweep`) both call."""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

ALGORITHMS = {
    "ppo": ("train.ppo_central", "PPO, centralised (SLASS-v0)"),
    "sac": ("train.sac_central", "SAC, centralised (SLASS-v0)"),
    "ppo-shared": ("train.ppo_shared", "PPO with a network shared by every robot (PettingZoo via SuperSuit)"),
    "ppo-multi": ("train.ppo_shared", "alias of ppo-shared"),
    "dagger": ("train.dagger_central", "DAgger: a centralised network imitates the paper's MI controller"),
    "dagger-shared": ("train.dagger_shared", "DAgger: one per-robot network, any K, imitates MI"),
}


def script(algo: str) -> ModuleType:
    """The training script of ``algo`` (a key of :data:`ALGORITHMS`)."""
    return importlib.import_module(ALGORITHMS[algo][0])


def run(algo: str, flags: list[str]) -> int:
    """Train ``slass train ALGO FLAGS`` here: 0, or 2 for bad flags or values (the message on stderr)."""
    try:
        return int(script(algo).main(flags) or 0)
    except SystemExit as e:  # argparse: 2 on bad flags, 0 after --help
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except ValueError as e:  # invalid values (SLASSConfig validation, ...)
        print(f"slass train {algo}: error: {e}", file=sys.stderr)
        return 2
