"""Helpers shared by the ``slass compare`` test files (not a test module)."""

from __future__ import annotations

from slass_lab.experiments.compare import main as compare_main


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``slass compare ARGV`` in-process: (exit code, stdout, stderr); argparse's SystemExit caught."""
    try:
        code = compare_main(argv)
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err
