"""Independent jobs on a backend, surviving the death of the processes that run them
(stdlib only; Ray is imported when asked for).

A job is ``fn(item)`` for a picklable module-level ``fn``: the trials of ``slass compare``
(:mod:`slass_lab.experiments.backends`) and the training runs of a campaign or a seed sweep
(:mod:`train.sweep`) both run through :func:`run_jobs`. The results come as the jobs
finish, in any order. Two backends:

``local``
    A pool of ``workers`` spawn-started processes (:func:`run_pool`). Each worker runs one job
    at a time, sent over its own pipe, so the pool always knows which job a worker was running.
    A worker that dies mid-job (SIGKILL by the OOM killer, a crash of native code) costs only
    that job: it runs again in a fresh worker, up to :data:`MAX_ATTEMPTS` times in all, then
    ``failed(item, reason)`` stands for its result. A worker whose parent is gone notices
    at once (:func:`die_with_parent`; within :data:`PARENT_POLL_S` seconds where that is not
    available) and exits, so no worker outlives its pool.
``ray``
    Ray tasks of one CPU each (:func:`run_ray`): a local Ray, or a cluster joined at
    ``address``. A task whose worker (or node) dies is retried by Ray on any live worker, up
    to :data:`MAX_ATTEMPTS` runs in all; an exception raised by ``fn`` is not retried.

``fresh=True`` runs every job in a process of its own (a new pool worker, Ray's
``max_calls=1``): nothing a job leaves in its process (torch's global state, memory) reaches
the next one.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Generator, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import connection
from typing import Any

#: Runs of one job whose worker died, before ``failed`` stands for its result.
MAX_ATTEMPTS = 3

#: How often a pool worker checks that the pool that started it is still alive (s).
PARENT_POLL_S = 0.5

#: One BLAS / OpenMP / torch thread per worker: the workers are the parallelism. These must be
#: in the environment when a worker starts, before it imports numpy.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: The backends of :func:`run_jobs`.
BACKENDS = ("local", "ray")


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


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


def describe_exit(code: int | None) -> str:
    """A worker's exit code in words."""
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "?"
        return f"was killed by signal {-code} ({name})"
    return f"exited with code {code}"


def die_with_parent(parent_pid: int) -> None:
    """In a child process: SIGTERM when its parent dies, however it dies (Linux's
    ``PR_SET_PDEATHSIG``; elsewhere nothing); exits now if ``parent_pid`` is already gone."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux: the pool's parent watch still ends its workers
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(70)


def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent_pid:  # re-parented: the pool is gone
            os._exit(70)


def _worker(conn: Any, parent_pid: int, fn: Callable[[Any], Any]) -> None:
    """A worker's loop: receive an item, send back ``fn(item)``; ``None`` or EOF ends it."""
    die_with_parent(parent_pid)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):
            return
        if item is None:
            return
        conn.send(fn(item))


@dataclass
class _Worker:
    process: Any
    conn: Any
    job: int | None = None  # index of the item it runs


class _Pool:
    def __init__(self, fn, items, max_attempts, failed, label, warn, fresh, daemon):
        self.ctx = mp.get_context("spawn")
        self.fn, self.items = fn, list(items)
        self.queue: deque[int] = deque(range(len(self.items)))
        self.max_attempts = max_attempts
        self.failed, self.label, self.warn = failed, label, warn
        self.fresh, self.daemon = fresh, daemon
        self.attempts: dict[int, int] = {}
        self.live: list[_Worker] = []

    def start(self) -> None:
        """A fresh worker, given the next job."""
        parent, child = self.ctx.Pipe()
        with single_thread_env():
            proc = self.ctx.Process(target=_worker, args=(child, os.getpid(), self.fn), daemon=self.daemon)
            proc.start()
        child.close()
        worker = _Worker(proc, parent)
        self.live.append(worker)
        self.assign(worker)

    def assign(self, worker: _Worker) -> bool:
        if not self.queue:
            worker.job = None
            return False
        worker.job = self.queue.popleft()
        try:
            worker.conn.send(self.items[worker.job])
        except OSError:  # it died between jobs: its sentinel says so next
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

    def died(self, worker: _Worker) -> Any:
        """Requeue the dead worker's job (or give it up: ``failed``'s result), start a fresh worker."""
        pid = worker.process.pid
        self.stop(worker, kill=True)
        how = describe_exit(worker.process.exitcode)
        job = worker.job
        result = None
        if job is not None:
            what = self.label(self.items[job])
            n = self.attempts[job] = self.attempts.get(job, 0) + 1
            if n < self.max_attempts:
                self.warn(
                    f"worker pid {pid} {how} running {what}; retrying it in a fresh worker "
                    f"(attempt {n + 1} of {self.max_attempts})"
                )
                self.queue.appendleft(job)
            else:
                self.warn(f"worker pid {pid} {how} running {what}; giving up after {n} attempts")
                reason = f"WorkerDied: the worker running {what} {how}, {n} times (out of memory?)"
                result = self.failed(self.items[job], reason)
        if self.queue:
            self.start()
        return result

    def results(self, workers: int) -> Iterator[Any]:
        for _ in range(min(workers, len(self.queue))):
            self.start()
        while self.live:
            ready = connection.wait([w.conn for w in self.live] + [w.process.sentinel for w in self.live])
            for worker in list(self.live):
                if worker.conn in ready:
                    try:
                        result = worker.conn.recv()
                        received = True
                    except (EOFError, OSError):
                        received = False
                    if received:
                        yield result
                        if self.fresh:  # one job per process: the next one in a new worker
                            self.stop(worker)
                            if self.queue:
                                self.start()
                        elif not self.assign(worker):
                            self.stop(worker)
                        continue
                elif worker.process.sentinel not in ready:
                    continue
                failed = self.died(worker)
                if failed is not None:
                    yield failed

    def close(self) -> None:
        for worker in list(self.live):  # only on an early exit: workers are mid-job
            self.stop(worker, kill=True)


def run_pool(
    fn: Callable[[Any], Any],
    items: list,
    workers: int,
    *,
    failed: Callable[[Any, str], Any],
    label: Callable[[Any], str] = repr,
    warn: Callable[[str], None] = _stderr,
    max_attempts: int = MAX_ATTEMPTS,
    fresh: bool = False,
    daemon: bool = True,
) -> Iterator[Any]:
    """``fn(item)`` for every item, as they finish, from ``workers`` spawn-started processes.

    ``failed(item, reason)`` is the result of an item whose worker died ``max_attempts`` times;
    ``label(item)`` names it in the warnings (``warn``). ``daemon=False`` lets a job start
    processes of its own (a daemonic process may not have children); the parent watch still
    ends a worker whose pool is gone.
    """
    pool = _Pool(fn, items, max_attempts, failed, label, warn, fresh, daemon)
    try:
        yield from pool.results(workers)
    finally:
        pool.close()


def run_ray(
    fn: Callable[[Any], Any],
    items: list,
    workers: int,
    address: str | None,
    *,
    failed: Callable[[Any, str], Any],
    max_attempts: int = MAX_ATTEMPTS,
    fresh: bool = False,
) -> Iterator[Any]:
    """``fn(item)`` for every item as Ray tasks of one CPU (``pip install 'slass[ray]'``).

    ``address`` joins a running cluster (``ray start --head`` prints it; ``"auto"`` finds the
    local one), else a local Ray of ``workers`` CPUs starts and stops here. A task whose worker
    dies is retried (``max_retries``); one that still fails, or raises, yields
    ``failed(item, reason)``.
    """
    try:
        import ray
        from ray.exceptions import RayError
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'slass[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": max(1, workers)}
        kwargs["runtime_env"] = {"env_vars": dict(SINGLE_THREAD_ENV)}
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
    try:
        options: dict[str, Any] = {"num_cpus": 1, "max_retries": max_attempts - 1, "retry_exceptions": False}
        if fresh:
            options["max_calls"] = 1
        remote = ray.remote(**options)(fn)
        pending = {remote.remote(item): item for item in items}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                item = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayError as e:  # the worker died on every attempt, fn raised, or Ray lost the task
                    result = failed(item, f"{type(e).__name__}: {(str(e).strip() or '?').splitlines()[0]}")
                yield result
    finally:
        if started_here:
            ray.shutdown()


def run_jobs(
    fn: Callable[[Any], Any],
    items: list,
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    failed: Callable[[Any, str], Any],
    label: Callable[[Any], str] = repr,
    warn: Callable[[str], None] = _stderr,
    max_attempts: int = MAX_ATTEMPTS,
    fresh: bool = False,
    inline: bool = False,
    daemon: bool = True,
) -> Generator[Any, None, None]:
    """``fn(item)`` for every item on ``backend`` (:data:`BACKENDS`), as they finish.

    ``inline=True`` runs a local backend of one worker in this process, in order (no retries:
    a death of this process is the caller's). ``address`` is for Ray only.

    Raises:
        ValueError: an unknown backend, ``workers < 1``, an ``address`` without Ray, or Ray missing.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: unknown {backend!r}; choose from {list(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    if address and backend != "ray":
        raise ValueError("address: joins a Ray cluster, so it needs backend 'ray'")
    if backend == "ray":
        yield from run_ray(fn, items, workers, address, failed=failed, max_attempts=max_attempts, fresh=fresh)
    elif inline and workers == 1:
        for item in items:
            yield fn(item)
    else:
        yield from run_pool(
            fn, items, workers, failed=failed, label=label, warn=warn, max_attempts=max_attempts, fresh=fresh,
            daemon=daemon,
        )  # fmt: skip
