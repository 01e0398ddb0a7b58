"""Result files of a sweep: one CSV per finished trial, written atomically, so that a
sweep killed at any moment resumes without redoing or losing a finished trial.

Layout of ``--out DIR``::

    .slass-compare.lock       held (fcntl) by the running sweep; names its pid
    trials/<key>.csv          rows of one finished trial (written to a temp file, then renamed)
    trials/<key>.error.json   a trial that failed: its error and traceback (retried on resume)
    trials/rejected/          trial files that failed validation on resume, moved aside
    results.csv               all trials' rows, assembled at the end
    summary.md, summary.json  the summary table
    fig1_trajectories.png, fig2a_rmse_vs_K.png, ...

Every temporary file is ``.<name>.<pid>.<random>.tmp`` beside its target and is removed
when the write fails (disk full, I/O error), so no sweep leaves one behind or meets
another's.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from .trials import BASE_COLUMNS, TrialSpec
from .validate import BadTrialFile, parse_trial_csv


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()


def atomic_write(path: Path, write: Callable[[IO[bytes]], object]) -> Path:
    """Call ``write(f)`` on a temp file unique to this process beside ``path``, then
    rename it to ``path``; on any failure the temp file is removed and the error raised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600: results are meant to be shared
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and e.errno is not None:  # name the file that could not be written
            raise OSError(e.errno, f"cannot write {path}: {e.strerror or e}") from e
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda f: f.write(text.encode()))


def columns_for(robots: int) -> list[str]:
    cols = list(BASE_COLUMNS)
    for r in range(robots):
        cols += [f"distance_{r}", f"x_{r}", f"y_{r}"]
    return cols


def spec_columns(spec: TrialSpec) -> list[str]:
    """The columns of a trial's file: :func:`columns_for` its K, then its measure's."""
    if not spec.measure:
        return columns_for(spec.robots)
    from .measures import MEASURES

    return columns_for(spec.robots) + list(MEASURES[spec.measure].columns)


def rows_to_csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({c: row.get(c, "") for c in columns})
    return buf.getvalue()


def report_io_error(prog: str, error: OSError, out: Path) -> int:
    """Say that an I/O error (disk full, ...) stopped the sweep writing to ``out`` and that a rerun
    resumes it; the exit code 1 of ``slass compare`` and ``slass study``."""
    print(
        f"{prog}: error: {error}\n{prog}: no temporary file is left behind; finished trials are kept in "
        f"{out}/trials: fix the cause and run the same command again to resume",
        file=sys.stderr,
    )
    return 1


def warn(message: str) -> None:
    print(f"slass compare: {message}", file=sys.stderr, flush=True)


class TrialStore:
    """Per-trial files under ``out/trials``; every file is validated before it is used."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.dir = self.out / "trials"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rejected: list[tuple[Path, str]] = []

    def csv_path(self, spec: TrialSpec) -> Path:
        return self.dir / f"{spec.key}.csv"

    def error_path(self, spec: TrialSpec) -> Path:
        return self.dir / f"{spec.key}.error.json"

    def reject(self, path: Path, reason: str) -> None:
        """Move a bad trial file to ``trials/rejected/`` and say so (by path)."""
        dest = self.dir / "rejected" / f"{path.name}.{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"
        dest.parent.mkdir(exist_ok=True)
        os.replace(path, dest)
        self.rejected.append((path, reason))
        warn(f"rejected {path}: {reason}; moved to {dest}; the trial runs again")

    def load_rows(self, spec: TrialSpec) -> list[dict] | None:
        """The validated rows of a finished trial; ``None`` if it has none (a bad file is
        rejected and counts as none)."""
        path = self.csv_path(spec)
        try:
            return parse_trial_csv(path.read_bytes(), spec, spec_columns(spec))
        except FileNotFoundError:
            return None
        except (OSError, BadTrialFile) as e:
            self.reject(path, str(e))
            return None

    def is_done(self, spec: TrialSpec) -> bool:
        """A valid trial CSV exists (an error record is not "done": it is retried)."""
        done = self.load_rows(spec) is not None
        if done and self.error_path(spec).exists():
            self.error_path(spec).unlink()  # a stale record of an earlier failure
        return done

    def save(self, result: dict) -> None:
        spec: TrialSpec = result["spec"]
        if "error" in result:
            record = {**result, "spec": spec.to_dict(), "trial_id": spec.trial_id}
            atomic_write_text(self.error_path(spec), json.dumps(record, indent=2))
        else:
            atomic_write_text(self.csv_path(spec), rows_to_csv(result["rows"], spec_columns(spec)))
            self.error_path(spec).unlink(missing_ok=True)

    def load_error(self, spec: TrialSpec) -> dict | None:
        path = self.error_path(spec)
        try:
            record = json.loads(path.read_text())
            if not isinstance(record, dict) or not isinstance(record.get("error"), str):
                raise ValueError("not an error record")
            return record
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as e:
            return {"error": f"unreadable error record {path.name}: {e}"}
