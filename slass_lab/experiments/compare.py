"""``slass compare``: the seeded policy x robots x trials grid of the paper's section IV.

Trial i uses the same seed, and the same source, for every policy and K (common random
numbers). Each finished trial is written at once (atomically) to ``OUT/trials`` under a
name that hashes everything deciding its result; started again, the same command
validates and skips finished trials and retries failed ones, so a killed sweep resumes and
ends with the same results as an uninterrupted one. Then ``results.csv``,
``summary.md``/``summary.json`` and the figures (Fig. 1 trajectories, Fig. 2a-d curves).

Exit codes: 0 every trial finished; 1 some trial failed (run again to retry) or an I/O error
(disk full, ...) stopped the sweep; 2 a usage or configuration error, or another sweep is
running on ``--out`` (nothing was run).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slass_env.argtypes import MAX_TRIALS, int_at_least, int_between, source_arg

from .grid import PAPER_CELLS, describe_source, parse_policies, parse_robots, trial_specs
from .lock import SweepLock, SweepLocked
from .storage import TrialStore, report_io_error
from .trials import SB3_SUFFIXES, TrialSpec

DEFAULTS: dict[str, Any] = {"policies": "mi,flocking,two-stage", "robots": "1,2,3", "trials": 100, "cycles": 500}
QUICK_TRIALS = 5


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slass compare",
        description="Run a seeded grid of policies x number of robots x trials and write results, summary and "
        "figures. Exit 0: all trials finished; 1: a trial failed (run again to retry it) or an I/O error; "
        "2: a usage or configuration error, or another sweep runs on --out.",
    )
    p.add_argument(
        "--policies",
        default=None,
        help="comma-separated policy specs: mi, flocking, two-stage, random, learned (the agent "
        "recommended for each K), sb3:MODEL (MODEL may contain {K}, e.g. sb3:mi_imitation_K{K}; suffixes "
        f"{SB3_SUFFIXES}) (default: {DEFAULTS['policies']})",
    )
    p.add_argument(
        "--robots", default=None, help=f"comma-separated numbers of robots K (default: {DEFAULTS['robots']})"
    )
    p.add_argument(
        "--trials", type=int_between(1, MAX_TRIALS), default=None, help="trials per cell (default: 100, the paper's)"
    )
    p.add_argument(
        "--cycles", type=int_at_least(1), default=None, help="max control cycles (default: 500, the paper's)"
    )
    p.add_argument(
        "--seed", type=int_at_least(0), default=0, help="base seed; trial i's seed derives from it (default: 0)"
    )
    p.add_argument(
        "--source",
        type=source_arg,
        default=None,
        help="the source of every trial: X,Y (fixed), or 'random' (trial i's source drawn once from the base "
        "seed and i, the same under every policy and K) (default: the paper's (100, 100))",
    )
    p.add_argument("--out", default="results/compare", help="output directory (default: results/compare)")
    p.add_argument(
        "--workers",
        type=int_at_least(1),
        default=os.cpu_count() or 1,
        help="parallel workers; 1 runs the trials in this process (default: the number of cores)",
    )
    p.add_argument(
        "--backend",
        choices=["process", "ray"],
        default="process",
        help="process: a local process pool (default); ray: Ray tasks",
    )
    p.add_argument("--address", default=None, help="Ray cluster address; needs --backend ray (default: a local Ray)")
    grid = p.add_mutually_exclusive_group()
    grid.add_argument(
        "--paper",
        action="store_true",
        help="exactly the paper's grid: MI for K = 1, 2, 3; flocking and two-stage for K = 2; "
        "100 trials, 500 cycles, its source (takes no --policies/--robots/--trials/--cycles/--source)",
    )
    grid.add_argument(
        "--quick",
        action="store_true",
        help=f"the paper's grid with {QUICK_TRIALS} trials (about a minute on 2 cores); an explicit --trials, "
        "--cycles or --source wins (takes no --policies/--robots)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@dataclass(frozen=True)
class Plan:
    cells: list[tuple[str, int]]
    trials: int
    cycles: int
    source: str | tuple[float, float] | None


def resolve(args: argparse.Namespace) -> Plan:
    """The grid the arguments ask for; ``ValueError`` for contradicting ones (never a silent override)."""
    if args.address is not None and args.backend != "ray":
        raise ValueError("--address is a Ray cluster's address: it needs --backend ray")
    given = [f"--{n}" for n in ("policies", "robots", "trials", "cycles", "source") if getattr(args, n) is not None]
    if args.paper and given:
        raise ValueError(
            f"--paper is exactly the paper's grid and takes no {', '.join(given)}; "
            "use --quick with --trials/--cycles, or --policies/--robots, for another grid"
        )
    if args.quick and any(g in given for g in ("--policies", "--robots")):
        raise ValueError("--quick is the paper's grid and takes no --policies/--robots; drop --quick for another grid")
    if args.paper or args.quick:
        cells = list(PAPER_CELLS)
        trials = args.trials or (QUICK_TRIALS if args.quick else DEFAULTS["trials"])
    else:
        robots = parse_robots(args.robots if args.robots is not None else DEFAULTS["robots"])
        policies = parse_policies(args.policies if args.policies is not None else DEFAULTS["policies"])
        cells = [(p, k) for p in policies for k in robots]
        trials = args.trials or DEFAULTS["trials"]
    return Plan(cells, trials, args.cycles or DEFAULTS["cycles"], args.source)


def prepare_out(out: Path) -> Path:
    """``out/trials`` created and writable, or a ``ValueError`` naming ``--out``."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a folder")
    try:
        (out / "trials").mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out / "trials", prefix=f".probe.{os.getpid()}.", suffix=".tmp")
        try:
            os.write(fd, b"probe")
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as e:
        raise ValueError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    return out


def _cost_rank(spec: TrialSpec) -> tuple:
    """Expensive trials first, so the pool's last minutes are not spent on one long trial."""
    heavy = {"mi": 2, "two-stage": 2, "flocking": 0, "random": 0}.get(spec.policy.partition(":")[0], 1)
    return (-heavy * spec.robots, spec.policy, spec.robots, spec.trial, spec.key)  # keys: a study mixes sources


def run_sweep(
    specs: list[TrialSpec],
    out: Path,
    *,
    workers: int,
    backend: str = "process",
    address: str | None = None,
    progress: bool = True,
) -> dict:
    """Run the specs without a valid trial file in ``out`` (failed ones included); return
    ``{"ran", "skipped", "errors", "retried_failed", "rejected"}``."""
    from tqdm import tqdm

    from .backends import run_local, run_ray

    store = TrialStore(out)
    todo = sorted((s for s in specs if not store.is_done(s)), key=_cost_rank)
    retried = sum(store.error_path(s).exists() for s in todo)
    skipped = len(specs) - len(todo)
    it = run_ray(todo, workers, address) if backend == "ray" else run_local(todo, workers)
    errors = 0
    bar = tqdm(total=len(specs), initial=skipped, desc="trials", unit="trial", disable=not progress)
    with closing(it), bar:  # on an error (disk full, ...) the workers are stopped at once
        for result in it:
            store.save(result)
            errors += "error" in result
            bar.update(1)
    return {
        "ran": len(todo),
        "skipped": skipped,
        "errors": errors,
        "retried_failed": retried,
        "rejected": len(store.rejected),
    }


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    command = "slass compare " + " ".join(argv if argv is not None else sys.argv[1:])
    try:
        plan = resolve(args)
        specs = trial_specs(plan.cells, plan.trials, plan.cycles, args.seed, plan.source)
        out = prepare_out(Path(args.out))
    except (ValueError, OSError) as e:
        parser.error(str(e))
    try:
        with SweepLock(out, command):
            summary, counts, wall = _sweep(args, plan, specs, out, command)
    except SweepLocked as e:
        parser.error(str(e))
    except OSError as e:
        return report_io_error("slass compare", e, out)
    from .summary import markdown_table

    print(markdown_table(summary))
    print(
        f"\n{counts['ran']} trials run ({counts['retried_failed']} retried after failing), {counts['skipped']} "
        f"already done, {summary['failed_trials']} failed, {counts['rejected']} trial file(s) rejected, "
        f"{wall:.0f} s; results in {out}/ (results.csv, summary.md, summary.json, figures)"
    )
    if summary["failed_trials"]:
        print(f"{summary['failed_trials']} trial(s) failed: run the same command again to retry them")
    return 1 if summary["failed_trials"] else 0


def _sweep(args: argparse.Namespace, plan: Plan, specs: list[TrialSpec], out: Path, command: str):
    from .outputs import write_outputs

    t0 = time.perf_counter()
    counts = run_sweep(
        specs, out, workers=args.workers, backend=args.backend, address=args.address, progress=not args.no_progress
    )
    wall = time.perf_counter() - t0
    meta = {
        "command": command,
        "trials": plan.trials,
        "cycles": plan.cycles,
        "seed": args.seed,
        "source": describe_source(plan.source),
        "source_setting": plan.source,
        "cells": plan.cells,
        "workers": args.workers,
        "backend": args.backend,
        "python": platform.python_version(),
        "last_invocation_wall_s": round(wall, 1),
        **counts,
    }
    return write_outputs(specs, out, plan.cycles, meta), counts, wall
