"""The trials of a sweep on the local pool of :mod:`slass_env.parallel`, which survives its
workers' deaths: a worker killed mid-trial (the OOM killer, a crash of native code) costs
only that trial, which runs again in a fresh worker, up to :data:`MAX_ATTEMPTS` times in
all, then is recorded as failed (:func:`slass_lab.experiments.trials.error_result`). A worker whose
sweep is gone exits within :data:`PARENT_POLL_S` seconds.
"""

from __future__ import annotations

from collections.abc import Iterator

from slass_env.parallel import MAX_ATTEMPTS, PARENT_POLL_S, SINGLE_THREAD_ENV, describe_exit, single_thread_env
from slass_env.parallel import run_pool as _run_jobs_pool

from .storage import warn
from .trials import TrialSpec, error_result, run_trial

__all__ = ["MAX_ATTEMPTS", "PARENT_POLL_S", "SINGLE_THREAD_ENV", "describe_exit", "run_pool", "single_thread_env"]


def trial_label(spec: TrialSpec) -> str:
    return f"trial {spec.key}"


def run_pool(specs: list[TrialSpec], workers: int, max_attempts: int = MAX_ATTEMPTS) -> Iterator[dict]:
    """The results of ``specs`` as they finish, from ``workers`` spawn-started processes."""
    yield from _run_jobs_pool(
        run_trial, specs, workers, failed=error_result, label=trial_label, warn=warn, max_attempts=max_attempts
    )
