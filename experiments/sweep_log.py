"""The resumable trial log of the small sweeps (:mod:`experiments.nlos_sweep`,
:mod:`experiments.recovery_sweep`): trials run in worker processes and are appended to a
JSONL file as they finish, so that a rerun skips the trials already done.

A line cut by a kill mid-write (the last one, unparsable) is dropped and its trial rerun.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path


def output_dir(parser: argparse.ArgumentParser, path: str | Path) -> Path:
    """``--out`` made (with its parents) and writable, or the parser's usage error (exit 2)
    naming it: a file in the way, a read-only or unwritable place."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        parser.error(f"--out {out}: {e.strerror or e}")
    if not os.access(out, os.W_OK):
        parser.error(f"--out {out}: the folder is not writable")
    return out


#: One BLAS / OpenMP thread per worker process: the workers are the parallelism.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def load_rows(log: Path) -> list[dict]:
    """The finished trials of ``log`` (none if it does not exist)."""
    rows = []
    for line in log.read_text().splitlines() if log.exists() else []:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a torn last line: that trial runs again
            continue
    return rows


def in_trial_order(rows: list[dict]) -> list[dict]:
    """``rows`` sorted by their ``trial`` (stable: cells keep their order within a trial), so
    that the statistics of a cell (its bootstrap CI resamples rows by index) do not depend on
    which worker finished first or on what an earlier, interrupted run had logged."""
    return sorted(rows, key=lambda r: r["trial"])


def run_logged(run_one: Callable[..., dict], jobs: Sequence[tuple], log: Path, workers: int) -> list[dict]:
    """``run_one(*job)`` for every job in ``workers`` processes, each result appended to ``log``
    as it finishes; returns the new results."""
    print(f"{len(jobs)} trials to run, {workers} worker(s)", flush=True)
    new = []
    torn = log.exists() and log.stat().st_size > 0 and not log.read_bytes().endswith(b"\n")
    with ProcessPoolExecutor(max_workers=workers) as pool, log.open("a") as f:
        if torn:  # end the cut line, so that the next result starts a line of its own
            f.write("\n")
        futures = [pool.submit(run_one, *job) for job in jobs]
        for n, fut in enumerate(as_completed(futures), 1):
            row = fut.result()
            new.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
            if n % 20 == 0 or n == len(futures):
                print(f"{n}/{len(futures)}", flush=True)
    return new
