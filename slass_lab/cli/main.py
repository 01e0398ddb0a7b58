"""The ``slass`` command: ``run``, ``compare``, ``study``, ``train``, ``bench``, ``calibrate``, ``warmup``.

Bad arguments exit with code 2 and a usage line (argparse); every subcommand has ``--help``.
"""

from __future__ import annotations

import argparse
import sys

from slass_env import __version__

from . import bench, calibrate, run, warmup

COMMANDS = ("run", "compare", "study", "train", "bench", "calibrate", "warmup")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slass", description="Multi-robot RF simultaneous localization and source seeking."
    )
    parser.add_argument("--version", action="version", version=f"slass {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{" + ",".join(COMMANDS) + "}")
    run.add_parser(sub)
    sub.add_parser(
        "compare",
        help="seeded policy x robots x trials grid (the paper's Fig. 1-2); see slass compare --help",
        add_help=False,
    )
    sub.add_parser(
        "study",
        help="a study beyond the paper's grid (team size, NLOS, recovery, ...) on compare's machinery; "
        "see slass study --list",
        add_help=False,
    )
    sub.add_parser("train", help="train an RL baseline; see slass train --help", add_help=False)
    bench.add_parser(sub)
    calibrate.add_parser(sub)
    warmup.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # compare and train own their flags: hand them everything after the subcommand
    if argv and argv[0] == "compare":
        from slass_lab.experiments.compare import main as compare_main

        return compare_main(argv[1:])
    if argv and argv[0] == "study":
        from slass_lab.experiments.studies.runner import main as study_main

        return study_main(argv[1:])
    if argv and argv[0] == "train":
        from train.cli import main as train_main

        return train_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
