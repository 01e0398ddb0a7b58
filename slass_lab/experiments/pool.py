"""A local pool of spawn-started worker processes that survives its workers' deaths.

Each worker runs one trial at a time, sent over its own pipe, so the pool always knows
which trial a worker was running. A worker that dies mid-trial (SIGKILL by the OOM killer,
a crash of native code) costs only that trial: it is run again in a fresh worker, up to
:data:`MAX_ATTEMPTS` times in all, then recorded as failed. A worker whose parent is gone
(the sweep was SIGKILLed) notices within :data:`PARENT_POLL_S` seconds and exits, so no
worker outlives its sweep.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import connection
from typing import Any

from .storage import warn
from .trials import TrialSpec, error_result, run_trial

#: Runs of one trial whose worker died, before the trial is recorded as failed.
MAX_ATTEMPTS = 3

#: How often a worker checks that the sweep that started it is still alive (s).
PARENT_POLL_S = 0.5

#: One BLAS / OpenMP / torch thread per worker: the workers are the parallelism. These must be
#: in the environment when a worker starts, before it imports numpy.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextmanager
def single_thread_env() -> Iterator[None]:
    """:data:`SINGLE_THREAD_ENV` in ``os.environ`` (inherited by workers started inside)."""
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent_pid:  # re-parented: the sweep is gone
            os._exit(70)


def _worker(conn: Any, parent_pid: int) -> None:
    """A worker's loop: receive a spec, send back its result; ``None`` or EOF ends it."""
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    while True:
        try:
            spec = conn.recv()
        except (EOFError, OSError):
            return
        if spec is None:
            return
        conn.send(run_trial(spec))


def describe_exit(code: int | None) -> str:
    """A worker's exit code in words."""
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "?"
        return f"was killed by signal {-code} ({name})"
    return f"exited with code {code}"


@dataclass
class _Worker:
    process: Any
    conn: Any
    spec: TrialSpec | None = None


class _Pool:
    def __init__(self, specs: list[TrialSpec], max_attempts: int):
        self.ctx = mp.get_context("spawn")
        self.queue: deque[TrialSpec] = deque(specs)
        self.max_attempts = max_attempts
        self.attempts: dict[TrialSpec, int] = {}
        self.live: list[_Worker] = []

    def start(self) -> None:
        """A fresh worker, given the next trial."""
        parent, child = self.ctx.Pipe()
        with single_thread_env():
            proc = self.ctx.Process(target=_worker, args=(child, os.getpid()), daemon=True)
            proc.start()
        child.close()
        worker = _Worker(proc, parent)
        self.live.append(worker)
        self.assign(worker)

    def assign(self, worker: _Worker) -> bool:
        if not self.queue:
            worker.spec = None
            return False
        worker.spec = self.queue.popleft()
        try:
            worker.conn.send(worker.spec)
        except OSError:  # it died between trials: its sentinel says so next
            pass
        return True

    def stop(self, worker: _Worker, kill: bool = False) -> None:
        self.live.remove(worker)
        if not kill:
            try:
                worker.conn.send(None)
            except OSError:
                pass
            worker.process.join(timeout=5)
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join()
        worker.conn.close()

    def died(self, worker: _Worker) -> dict | None:
        """Requeue the dead worker's trial (or give it up), start a fresh worker."""
        pid = worker.process.pid
        self.stop(worker, kill=True)
        how = describe_exit(worker.process.exitcode)
        spec = worker.spec
        result = None
        if spec is not None:
            n = self.attempts[spec] = self.attempts.get(spec, 0) + 1
            if n < self.max_attempts:
                warn(
                    f"worker pid {pid} {how} running trial {spec.key}; retrying it in a fresh worker "
                    f"(attempt {n + 1} of {self.max_attempts})"
                )
                self.queue.appendleft(spec)
            else:
                warn(f"worker pid {pid} {how} running trial {spec.key}; giving up after {n} attempts")
                result = error_result(
                    spec, f"WorkerDied: the worker running this trial {how}, {n} times (out of memory?)"
                )
        if self.queue:
            self.start()
        return result

    def results(self, workers: int) -> Iterator[dict]:
        for _ in range(min(workers, len(self.queue))):
            self.start()
        while self.live:
            ready = connection.wait([w.conn for w in self.live] + [w.process.sentinel for w in self.live])
            for worker in list(self.live):
                if worker.conn in ready:
                    try:
                        result = worker.conn.recv()
                    except (EOFError, OSError):
                        result = None
                    if result is not None:
                        yield result
                        if not self.assign(worker):
                            self.stop(worker)
                        continue
                elif worker.process.sentinel not in ready:
                    continue
                failed = self.died(worker)
                if failed is not None:
                    yield failed

    def close(self) -> None:
        for worker in list(self.live):  # only on an early exit: workers are mid-trial
            self.stop(worker, kill=True)


def run_pool(specs: list[TrialSpec], workers: int, max_attempts: int = MAX_ATTEMPTS) -> Iterator[dict]:
    """The results of ``specs`` as they finish, from ``workers`` spawn-started processes."""
    pool = _Pool(specs, max_attempts)
    try:
        yield from pool.results(workers)
    finally:
        pool.close()
