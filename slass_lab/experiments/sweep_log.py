"""The resumable trial log of the safety study (:mod:`slass_lab.experiments.safety`, not yet a
:mod:`slass_lab.experiments.studies` definition): trials run in worker processes and are appended to a
JSONL file as they finish, so that a rerun skips the trials already done.

A line cut by a kill mid-write (the last one, unparsable) is dropped and its trial rerun.
Each row carries its sweep's key (:func:`sweep_key` of what decides the trials beyond the
cell and the index: the base seed, the cycle count): a rerun with another base seed or cycle
count runs its own trials instead of reusing the others'. One sweep at a time per ``--out``:
:func:`output_dir` holds the folder's lock until the process exits (a second sweep there
would log every trial twice).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

#: The locks of the ``--out`` folders this process holds (released when it exits).
_HELD: dict = {}


def sweep_key(**identity: object) -> str:
    """A short digest of what decides a sweep's trials beyond (cell, index)."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:16]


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


#: One BLAS / OpenMP thread per worker process: the workers are the parallelism.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def load_rows(log: Path, key: str | None = None) -> list[dict]:
    """The finished trials of ``log`` (none if it does not exist); with ``key``, only those of
    that sweep (:func:`sweep_key`)."""
    rows = []
    for line in log.read_text().splitlines() if log.exists() else []:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:  # a torn last line: that trial runs again
            continue
        if key is None or (isinstance(row, dict) and row.get("sweep") == key):
            rows.append(row)
    return rows


def in_trial_order(rows: list[dict]) -> list[dict]:
    """``rows`` sorted by their ``trial`` (stable: cells keep their order within a trial), so
    that the statistics of a cell (its bootstrap CI resamples rows by index) do not depend on
    which worker finished first or on what an earlier, interrupted run had logged."""
    return sorted(rows, key=lambda r: r["trial"])


def run_logged(
    run_one: Callable[..., dict], jobs: Sequence[tuple], log: Path, workers: int, key: str | None = None
) -> list[dict]:
    """``run_one(*job)`` for every job in ``workers`` processes, each result appended to ``log``
    as it finishes (stamped ``"sweep": key``); returns the new results."""
    print(f"{len(jobs)} trials to run, {workers} worker(s)", flush=True)
    new = []
    torn = log.exists() and log.stat().st_size > 0 and not log.read_bytes().endswith(b"\n")
    with ProcessPoolExecutor(max_workers=workers) as pool, log.open("a") as f:
        if torn:  # end the cut line, so that the next result starts a line of its own
            f.write("\n")
        futures = [pool.submit(run_one, *job) for job in jobs]
        for n, fut in enumerate(as_completed(futures), 1):
            row = fut.result()
            if key is not None:
                row = {**row, "sweep": key}
            new.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
            if n % 20 == 0 or n == len(futures):
                print(f"{n}/{len(futures)}", flush=True)
    return new
