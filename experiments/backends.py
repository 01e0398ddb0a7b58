"""Where the trials run: in-process, a local process pool, or Ray.

Every backend yields the results of :func:`experiments.trials.run_trial` as the trials
finish (in any order); the sweep sorts them, so the results do not depend on the backend
or the number of workers (except the measured decision times).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from .trials import TrialSpec, run_trial

#: One BLAS / OpenMP / torch thread per worker: the workers are the parallelism. These must be
#: in the environment when a worker starts, before it imports numpy.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run_local(specs: list[TrialSpec], workers: int) -> Iterator[dict]:
    """In this process for ``workers == 1``, else a spawn-started process pool."""
    if workers <= 1:
        for spec in specs:
            yield run_trial(spec)
        return
    ctx = mp.get_context("spawn")
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)  # inherited by the spawned workers
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            pending = {pool.submit(run_trial, s) for s in specs}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_ray(specs: list[TrialSpec], workers: int, address: str | None) -> Iterator[dict]:
    """Ray tasks (``pip install 'slass[ray]'``); ``address`` joins a cluster, else a local Ray."""
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'slass[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        kwargs = {"address": address} if address else {"num_cpus": max(1, workers)}
        kwargs["runtime_env"] = {"env_vars": dict(SINGLE_THREAD_ENV)}
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
    try:
        remote = ray.remote(num_cpus=1)(run_trial)
        pending = [remote.remote(s) for s in specs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()
