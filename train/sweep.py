"""Training runs as jobs on a backend (:mod:`slass_env.parallel`): the campaign's plan
(:mod:`train.campaign`) and ``slass train ALGO --seeds ...`` sweeps.

A run is a :class:`RunJob` (the ``slass train`` arguments and the run's folder);
:func:`train_run` trains it in the process that runs the job, with ``--resume``: a run whose
``metadata.json`` exists is finished and skipped, any other continues from its latest
checkpoint (:mod:`train.resume`), so a run whose worker died (SIGKILL, a lost Ray node) and
that the backend runs again on another worker loses only the steps since that checkpoint.
Every run is a process of its own (``fresh``), on one torch thread, as a run started by
hand: the same seed gives the same weights on every backend.

Exclusivity is the run's own lock (``<run>/.train.lock``, :func:`train.record.lock_run`):
a run that another trainer holds (a second campaign on the same ``--out``) is waited for
up to ``lock_wait_s`` seconds (the lock of a dead node on a network file system lasts until
the server notices), then reported failed with the lock's message; nothing in it changes.

What the run printed goes to ``<run>/train.log``, after one line per attempt
(``attempt on <host> pid <pid>``).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable, Generator
from dataclasses import dataclass
from pathlib import Path

from train.record import RUN_LOCK

#: The log of a run's attempts and output, in its folder.
LOG = "train.log"
#: How long a run waits for another trainer's lock on it before it is reported failed (s).
LOCK_WAIT_S = 120.0


@dataclass(frozen=True)
class RunJob:
    """One training run: ``argv`` is ``slass train ALGO FLAGS`` (without ``--resume``) and
    trains into ``out/name`` (its ``--out`` and ``--run-name``)."""

    name: str
    argv: tuple[str, ...]
    out: str
    lock_wait_s: float = LOCK_WAIT_S

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.name


def _wait_for_lock(run_dir: Path, wait_s: float) -> bool:
    """True once nobody holds ``run_dir``'s run lock (within ``wait_s`` seconds)."""
    import fcntl

    deadline = time.monotonic() + wait_s
    with open(run_dir / RUN_LOCK, "a") as f:
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.5)
                continue
            fcntl.flock(f, fcntl.LOCK_UN)  # the trainer takes it itself
            return True


def summary(job: RunJob, status: str, wall_s: float | None = None, error: str | None = None) -> dict:
    """The line of ``job`` in the summary table: from its ``metadata.json`` when it has one."""
    meta_path = job.run_dir / "metadata.json"
    meta = {}
    if status != "failed" and meta_path.exists():
        with contextlib.suppress(OSError, ValueError):
            meta = json.loads(meta_path.read_text())
    return {
        "run": job.name,
        "status": status,
        "steps": meta.get("total_timesteps"),
        "final_eval": meta.get("final_eval"),
        "resumed_from": meta.get("resumed_from"),
        "wall_time_s": meta.get("wall_time_s", wall_s),
        "error": error,
    }


def _last_error(log: Path) -> str:
    try:
        lines = [line.strip() for line in log.read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return "?"
    errors = [line for line in lines if "error" in line.lower()]
    return (errors or lines or ["?"])[-1]


def train_run(job: RunJob) -> dict:
    """Train (or resume, or skip) ``job`` here; its :func:`summary`: status ``"done"`` (finished
    before), ``"trained"`` or ``"failed"`` (with the error)."""
    from train.algorithms import run

    run_dir = job.run_dir
    if (run_dir / "metadata.json").exists():
        return summary(job, "done")
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not _wait_for_lock(run_dir, job.lock_wait_s):
        return summary(
            job, "failed", 0.0,
            f"another slass train is training this run now (it holds {run_dir / RUN_LOCK}); "
            f"waited {job.lock_wait_s:.0f} s",
        )  # fmt: skip
    log = run_dir / LOG
    with open(log, "a", buffering=1) as f:
        f.write(f"attempt on {socket.gethostname()} pid {os.getpid()} at {time.strftime('%Y-%m-%dT%H:%M:%S')}\n")
        try:
            with contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
                code = run(job.argv[0], [*job.argv[1:], "--resume"])
        except Exception as e:  # noqa: BLE001 - a crash of the trainer is this run's failure, not the campaign's
            traceback.print_exc(file=f)
            return summary(job, "failed", time.perf_counter() - t0, f"{type(e).__name__}: {e}")
    wall = time.perf_counter() - t0
    if code != 0 or not (run_dir / "metadata.json").exists():
        return summary(job, "failed", wall, f"exit {code}: {_last_error(log)} (see {log})")
    return summary(job, "trained", wall)


def failed_run(job: RunJob, reason: str) -> dict:
    """The summary of a run whose every attempt lost its worker."""
    return summary(job, "failed", None, reason)


def _warn(message: str) -> None:
    print(f"slass train: {message}", file=sys.stderr, flush=True)


def run_jobs(
    jobs: list[RunJob],
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """Every job on ``backend`` (:func:`slass_env.parallel.run_jobs`), a progress line per
    finished run (``progress``, default stdout); the summaries in the order of ``jobs``."""
    from slass_env.parallel import run_jobs as run_on_backend

    say = progress or (lambda line: print(line, flush=True))
    by_name: dict[str, dict] = {}
    results: Generator[dict, None, None] = run_on_backend(
        train_run, jobs, backend=backend, workers=workers, address=address, failed=failed_run,
        label=lambda job: f"run {job.name}", warn=_warn, fresh=True, daemon=False,
    )  # fmt: skip
    try:
        for result in results:
            by_name[result["run"]] = result
            say(f"[{len(by_name)}/{len(jobs)}] {progress_line(result)}")
    finally:  # an interrupt stops the workers now, not when the generator is collected
        results.close()
    return [by_name[job.name] for job in jobs]


def _eval_text(final_eval: object) -> str:
    """The success rate of every evaluation set of the final evaluation (``paper 80%, random 75%``)."""
    if not isinstance(final_eval, dict):
        return "-"
    rates = [
        f"{name} {m['success_rate']:.0%}"
        for name, m in final_eval.items()
        if isinstance(m, dict) and isinstance(m.get("success_rate"), (int, float))
    ]
    return ", ".join(rates) or "-"


def progress_line(s: dict) -> str:
    if s["status"] == "failed":
        return f"{s['run']}: failed: {s['error']}"
    resumed = f", resumed from {s['resumed_from']}" if s.get("resumed_from") else ""
    return f"{s['run']}: {s['status']} ({s['steps']} steps{resumed}, final eval {_eval_text(s['final_eval'])})"


def summary_table(summaries: list[dict]) -> str:
    """One row per run: run, status, steps, final evaluation (success rates), wall time."""
    head = ("run", "status", "steps", "final eval (success)", "wall time")
    rows = [
        (
            s["run"],
            s["status"],
            "-" if s["steps"] is None else str(s["steps"]),
            _eval_text(s["final_eval"]) if s["status"] != "failed" else (s["error"] or "?")[:60],
            "-" if s["wall_time_s"] is None else f"{float(s['wall_time_s']):.0f} s",
        )
        for s in summaries
    ]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [head, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
