"""``slass train ALGO [FLAGS]``: train an RL baseline.

ALGO is ``ppo`` (centralised PPO on ``SLASS-v0``), ``sac`` (centralised SAC) or
``ppo-shared`` (one PPO network shared by every robot, PettingZoo env via SuperSuit;
``ppo-multi`` is an alias) or ``dagger`` (a centralised network imitating MI, DAgger) or ``dagger-shared`` (one
per-robot network for any K imitating MI).
``slass train ALGO --help`` lists the flags, one per field of
the script's config dataclass. Returns an exit code (2 for bad arguments).

``slass train ALGO --seeds 0,1,2 [--backend local|ray] [--address ADDR] [--parallel N] FLAGS``
trains one run per seed (``<run-name or ALGO_K<K>>_s<seed>`` under ``--out``), each resuming
from its latest checkpoint, on the backends of a campaign (:mod:`train.sweep`): a pool of
``--parallel`` processes, or Ray tasks (a local Ray, or the cluster at ``--address``); a
progress line per finished run and a summary table at the end; exit 1 when a run failed.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path
from typing import Any

from train.algorithms import ALGORITHMS, run, script

USAGE = "usage: slass train {" + ",".join(ALGORITHMS) + "} [FLAGS]  (slass train ALGO --help lists the flags)"
SWEEP_USAGE = (
    "usage: slass train ALGO --seeds S1,S2,... [--backend {local,ray}] [--address ADDR] [--parallel N] "
    "[--lock-wait SECONDS] [FLAGS]"
)
SWEEP_HELP = """\
seed sweeps (one run per seed, each resumed from its latest checkpoint, on a backend):
  --seeds S1,S2,...     the training seeds (replaces --seed); runs <run-name or ALGO_K<K>>_s<seed>
  --backend {local,ray} local: a pool of --parallel processes (default); ray: Ray tasks that a
                        dead worker's run restarts on another worker, from its checkpoint
  --address ADDR        with --backend ray: join the cluster at ADDR (else a local Ray)
  --parallel N          runs at once (local pool; CPUs of a local Ray); default 1
  --lock-wait SECONDS   wait this long for a run another trainer holds, then fail it (default 120)"""


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, file=sys.stdout if argv else sys.stderr)
        if argv:
            print("\n".join(f"  {name:<11} {doc}" for name, (_, doc) in ALGORITHMS.items()))
            print(SWEEP_HELP)
            return 0
        print("slass train: error: choose an algorithm", file=sys.stderr)
        return 2
    algo, rest = argv[0], argv[1:]
    if algo not in ALGORITHMS:
        print(USAGE, file=sys.stderr)
        print(f"slass train: error: unknown algorithm {algo!r}; choose from {list(ALGORITHMS)}", file=sys.stderr)
        return 2
    if any(a == "--seeds" or a.startswith("--seeds=") for a in rest):
        try:
            return _sweep(algo, rest)
        except SystemExit as e:  # argparse or a run's flags: 2, with the usage line
            return e.code if isinstance(e.code, int) else 2
        except ValueError as e:  # Ray missing
            print(f"slass train {algo}: error: {e}", file=sys.stderr)
            return 2
    previous = _stop_the_group_on_sigterm()
    try:
        return run(algo, rest)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _sweep_parser(algo: str) -> argparse.ArgumentParser:
    from slass_env.argtypes import csv_list, finite_float, int_at_least
    from slass_env.parallel import BACKENDS
    from train.sweep import LOCK_WAIT_S

    usage = SWEEP_USAGE.removeprefix("usage: ")
    p = argparse.ArgumentParser(prog=f"slass train {algo}", usage=usage, allow_abbrev=False, add_help=False)
    p.add_argument("--seeds", type=csv_list(int_at_least(0)), required=True)
    p.add_argument("--backend", choices=BACKENDS, default="local")
    p.add_argument("--address", default=None)
    p.add_argument("--parallel", type=int_at_least(1), default=1)
    p.add_argument("--lock-wait", type=finite_float, default=LOCK_WAIT_S)
    return p


def _sweep(algo: str, rest: list[str]) -> int:
    """``slass train ALGO --seeds ...``: one run per seed on a backend; the summary table."""
    from train.sweep import RunJob, run_jobs, summary_table

    module = script(algo)
    p = _sweep_parser(algo)
    sweep, flags = p.parse_known_args(rest)
    if sweep.address and sweep.backend != "ray":
        p.error("--address joins a Ray cluster: it needs --backend ray")
    if not sweep.lock_wait >= 0:
        p.error(f"--lock-wait: expected seconds >= 0, got {sweep.lock_wait}")
    for flag in ("--seed", "--ship-as"):
        if any(a == flag or a.startswith(flag + "=") for a in flags):
            p.error(f"{flag} with --seeds: " + ("the seeds are --seeds" if flag == "--seed" else "one agent per seed"))
    flags = [a for a in flags if a not in ("--resume", "--no-resume")]  # every run of a sweep resumes
    first = module.parse([*flags, "--seed", str(sweep.seeds[0])])  # bad flags: exit 2 before any run
    base = first.run_name or f"{algo.replace('-', '_')}_K{first.num_robots}"
    out = str(Path(first.out).resolve())  # absolute: a Ray worker's folder is not ours
    jobs = []
    for seed in sweep.seeds:
        argv = [*flags, "--seed", str(seed), "--run-name", f"{base}_s{seed}", "--out", out]
        module.parse(argv)
        jobs.append(RunJob(f"{base}_s{seed}", (algo, *argv), out, sweep.lock_wait))
    summaries = run_jobs(jobs, sweep.backend, sweep.parallel, sweep.address)
    print(summary_table(summaries), flush=True)
    return 1 if any(s["status"] == "failed" for s in summaries) else 0


def _stop_the_group_on_sigterm() -> Any:
    """A trainer that leads its process group (as a shell starts it) passes a SIGTERM on to
    the group: its collection workers stop with it, not orphaned (a SIGKILL too: they die with
    their parent, :func:`slass_env.parallel.die_with_parent`).
    Returns the previous handler (None when nothing was installed)."""
    if os.getpgrp() != os.getpid():
        return None

    def stop(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.killpg(0, signal.SIGTERM)  # the workers, then this process (default action)

    return signal.signal(signal.SIGTERM, stop)


if __name__ == "__main__":
    sys.exit(main())
