"""``slass train ALGO [FLAGS]``: train an RL baseline.

ALGO is ``ppo`` (centralised PPO on ``SLASS-v0``), ``sac`` (centralised SAC) or
``ppo-shared`` (one PPO network shared by every robot, PettingZoo env via SuperSuit;
``ppo-multi`` is an alias) or ``dagger`` (a centralised network imitating MI, DAgger) or ``dagger-shared`` (one
per-robot network for any K imitating MI).
``slass train ALGO --help`` lists the flags, one per field of
the script's config dataclass. Returns an exit code (2 for bad arguments).
"""

from __future__ import annotations

import os
import signal
import sys

ALGORITHMS = {
    "ppo": ("train.ppo_central", "PPO, centralised (SLASS-v0)"),
    "sac": ("train.sac_central", "SAC, centralised (SLASS-v0)"),
    "ppo-shared": ("train.ppo_shared", "PPO with a network shared by every robot (PettingZoo via SuperSuit)"),
    "ppo-multi": ("train.ppo_shared", "alias of ppo-shared"),
    "dagger": ("train.dagger_central", "DAgger: a centralised network imitates the paper's MI controller"),
    "dagger-shared": ("train.dagger_shared", "DAgger: one per-robot network, any K, imitates MI"),
}

USAGE = "usage: slass train {" + ",".join(ALGORITHMS) + "} [FLAGS]  (slass train ALGO --help lists the flags)"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, file=sys.stdout if argv else sys.stderr)
        if argv:
            print("\n".join(f"  {name:<11} {doc}" for name, (_, doc) in ALGORITHMS.items()))
            return 0
        print("slass train: error: choose an algorithm", file=sys.stderr)
        return 2
    algo, rest = argv[0], argv[1:]
    if algo not in ALGORITHMS:
        print(USAGE, file=sys.stderr)
        print(f"slass train: error: unknown algorithm {algo!r}; choose from {list(ALGORITHMS)}", file=sys.stderr)
        return 2
    import importlib

    module = importlib.import_module(ALGORITHMS[algo][0])
    previous = _stop_the_group_on_sigterm()
    try:
        return int(module.main(rest) or 0)
    except SystemExit as e:  # argparse: 2 on bad flags, 0 after --help
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except ValueError as e:  # invalid values (SLASSConfig validation, ...)
        print(f"slass train {algo}: error: {e}", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _stop_the_group_on_sigterm() -> object:
    """A trainer that leads its process group (a campaign starts it so, and so does a shell)
    passes a SIGTERM on to the group: its collection workers stop with it, not orphaned.
    Returns the previous handler (None when nothing was installed)."""
    if os.getpgrp() != os.getpid():
        return None

    def stop(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.killpg(0, signal.SIGTERM)  # the workers, then this process (default action)

    return signal.signal(signal.SIGTERM, stop)


if __name__ == "__main__":
    sys.exit(main())
