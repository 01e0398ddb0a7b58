"""Where the trials run: in-process, a local process pool, or Ray (:mod:`slass_env.parallel`,
the backends the training campaigns share).

Every backend yields the results of :func:`slass_lab.experiments.trials.run_trial` as the trials
finish (in any order); the sweep sorts them, so the results do not depend on the backend
or the number of workers (except the measured decision times). A worker killed mid-trial
costs only that trial, which runs again in a fresh worker (at most
:data:`slass_env.parallel.MAX_ATTEMPTS` runs in all) on both the local pool and Ray.
"""

from __future__ import annotations

from collections.abc import Generator

from slass_env import parallel

from .pool import SINGLE_THREAD_ENV, run_pool
from .trials import TrialSpec, error_result, run_trial

__all__ = ["SINGLE_THREAD_ENV", "run_local", "run_ray"]


def run_local(specs: list[TrialSpec], workers: int) -> Generator[dict, None, None]:
    """In this process for ``workers == 1``, else the fault-tolerant pool of :mod:`.pool`."""
    if workers <= 1:
        for spec in specs:
            yield run_trial(spec)
        return
    yield from run_pool(specs, workers)


def run_ray(specs: list[TrialSpec], workers: int, address: str | None) -> Generator[dict, None, None]:
    """Ray tasks (``pip install 'slass[ray]'``); ``address`` joins a cluster, else a local Ray.

    A task whose worker dies is retried by Ray (``max_retries``); one that still fails is
    recorded as a failed trial.
    """
    yield from parallel.run_ray(run_trial, specs, workers, address, failed=error_result)
