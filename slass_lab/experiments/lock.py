"""One sweep at a time per ``--out``: an exclusive ``fcntl`` lock on ``OUT/.slass-compare.lock``.

The kernel drops the lock when the holder exits, however it exits (SIGKILL included), so a
killed sweep never blocks its resume. The file holds the holder's pid and command, which a
second sweep refused the lock reports.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

LOCK_NAME = ".slass-compare.lock"


class SweepLocked(RuntimeError):
    """Another sweep holds the lock of this ``--out``."""


class SweepLock:
    """``with SweepLock(out, command):`` holds the lock; :class:`SweepLocked` if taken."""

    def __init__(self, out: Path, command: str = ""):
        self.path = Path(out) / LOCK_NAME
        self.command = command
        self.fd: int | None = None

    def holder(self) -> str:
        """Who holds the lock, as the holder wrote it."""
        try:
            info = json.loads(self.path.read_text() or "{}")
        except (OSError, ValueError):
            info = {}
        pid = info.get("pid", "unknown")
        since = info.get("started", "")
        cmd = info.get("command", "")
        return f"pid {pid}" + (f", started {since}" if since else "") + (f": {cmd}" if cmd else "")

    def __enter__(self) -> SweepLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise SweepLocked(
                f"--out {self.path.parent}: another sweep is running on it ({self.holder()}); "
                "wait for it to finish or use another --out"
            ) from None
        info = {"pid": os.getpid(), "started": time.strftime("%Y-%m-%d %H:%M:%S"), "command": self.command}
        self.fd = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
        except OSError:  # a full disk: the lock holds all the same, only its note is missing
            pass
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            try:
                os.ftruncate(self.fd, 0)
            except OSError:
                pass
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None
