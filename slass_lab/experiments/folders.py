"""An output folder of a command that writes files (``slass run``, the learned report):
made, writable and, when asked, locked for the process, or the parser's usage error."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

#: The locks of the ``--out`` folders this process holds (released when it exits).
_HELD: dict = {}


def output_dir(parser: argparse.ArgumentParser, path: str | Path, lock: bool = True) -> Path:
    """``--out`` made (with its parents), writable and (``lock``) locked for this process, or the
    parser's usage error (exit 2) naming it: a file in the way, a read-only or unwritable place,
    or another sweep running there."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        parser.error(f"--out {out}: {e.strerror or e}")
    if not os.access(out, os.W_OK):
        parser.error(f"--out {out}: the folder is not writable")
    from .lock import SweepLock, SweepLocked

    key = out.resolve()
    if lock and key not in _HELD:  # this process holds it already: a second sweep of its own, one after the other
        try:
            _HELD[key] = SweepLock(out, " ".join(sys.argv)).__enter__()
        except SweepLocked as e:
            parser.error(str(e))
    return out
