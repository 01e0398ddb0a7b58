"""Where the trials run: in-process, a local process pool, or Ray.

Every backend yields the results of :func:`slass_lab.experiments.trials.run_trial` as the trials
finish (in any order); the sweep sorts them, so the results do not depend on the backend
or the number of workers (except the measured decision times). A worker killed mid-trial
costs only that trial, which runs again in a fresh worker (at most
:data:`slass_lab.experiments.pool.MAX_ATTEMPTS` runs in all) on both the local pool and Ray.
"""

from __future__ import annotations

from collections.abc import Iterator

from .pool import MAX_ATTEMPTS, SINGLE_THREAD_ENV, run_pool
from .trials import TrialSpec, error_result, run_trial

__all__ = ["SINGLE_THREAD_ENV", "run_local", "run_ray"]


def run_local(specs: list[TrialSpec], workers: int) -> Iterator[dict]:
    """In this process for ``workers == 1``, else the fault-tolerant pool of :mod:`.pool`."""
    if workers <= 1:
        for spec in specs:
            yield run_trial(spec)
        return
    yield from run_pool(specs, workers)


def run_ray(specs: list[TrialSpec], workers: int, address: str | None) -> Iterator[dict]:
    """Ray tasks (``pip install 'slass[ray]'``); ``address`` joins a cluster, else a local Ray.

    A task whose worker dies is retried by Ray (``max_retries``); one that still fails is
    recorded as a failed trial.
    """
    try:
        import ray
        from ray.exceptions import RayError
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'slass[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        kwargs = {"address": address} if address else {"num_cpus": max(1, workers)}
        kwargs["runtime_env"] = {"env_vars": dict(SINGLE_THREAD_ENV)}
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
    try:
        remote = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1, retry_exceptions=False)(run_trial)
        pending = {remote.remote(s): s for s in specs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                spec = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayError as e:  # the worker died on every attempt, or Ray lost the task
                    result = error_result(spec, f"{type(e).__name__}: {(str(e).strip() or '?').splitlines()[0]}")
                yield result
    finally:
        if started_here:
            ray.shutdown()
