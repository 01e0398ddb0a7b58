"""``slass compare``: the seeded policy x robots x trials grid of the paper's section IV.

Trial i uses the same seed for every policy and K (common random numbers). Each finished
trial is written at once (atomically) to ``OUT/trials``; started again, the same command
skips finished trials, so a killed sweep resumes and ends with the same results as an
uninterrupted one. Then ``results.csv``, ``summary.md``/``summary.json`` and the figures
(Fig. 1 trajectories, Fig. 2a-d curves) are written.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from slass_env.argtypes import int_at_least

from .storage import TrialStore, atomic_write_text, columns_for, rows_to_csv
from .trials import TrialSpec, trial_seed

PAPER_CELLS = [("mi", 1), ("mi", 2), ("mi", 3), ("flocking", 2), ("two-stage", 2)]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slass compare",
        description="Run a seeded grid of policies x number of robots x trials and write results, summary and figures.",
    )
    p.add_argument(
        "--policies",
        default="mi,flocking,two-stage",
        help="comma-separated policy specs: mi, flocking, two-stage, random, sb3:MODEL "
        "(MODEL may contain {K}, e.g. sb3:ppo_K{K}) (default: mi,flocking,two-stage)",
    )
    p.add_argument("--robots", default="1,2,3", help="comma-separated numbers of robots K (default: 1,2,3)")
    p.add_argument("--trials", type=int_at_least(1), default=100, help="trials per cell (default: 100, the paper's)")
    p.add_argument("--cycles", type=int_at_least(1), default=500, help="max control cycles (default: 500, the paper's)")
    p.add_argument(
        "--seed", type=int_at_least(0), default=0, help="base seed; trial i's seed derives from it (default: 0)"
    )
    p.add_argument("--out", default="results/compare", help="output directory (default: results/compare)")
    p.add_argument(
        "--workers",
        type=int_at_least(1),
        default=os.cpu_count() or 1,
        help="parallel workers (default: the number of cores)",
    )
    p.add_argument(
        "--backend",
        choices=["process", "ray"],
        default="process",
        help="process: a local process pool (default); ray: Ray tasks",
    )
    p.add_argument("--address", default=None, help="Ray cluster address for --backend ray (default: a local Ray)")
    grid = p.add_mutually_exclusive_group()
    grid.add_argument(
        "--paper",
        action="store_true",
        help="exactly the paper's grid: MI for K = 1, 2, 3; flocking and two-stage for K = 2; "
        "100 trials, 500 cycles (overrides --policies/--robots)",
    )
    grid.add_argument("--quick", action="store_true", help="the paper's grid with 5 trials (a few minutes on 2 cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def grid_cells(args: argparse.Namespace) -> list[tuple[str, int]]:
    """(policy spec, K) cells of the grid."""
    from policies.registry import available

    if args.paper or args.quick:
        return list(PAPER_CELLS)
    specs = [s.strip() for s in args.policies.split(",") if s.strip()]
    if not specs:
        raise ValueError("--policies: give at least one policy")
    for s in specs:
        name = s.partition(":")[0]
        if name not in available():
            raise ValueError(f"--policies: unknown policy {name!r}; available: {available()}")
        if name == "sb3" and not s.partition(":")[2]:
            raise ValueError("--policies: sb3 needs a model, e.g. sb3:ppo_K{K}")
    try:
        robots = [int(r) for r in args.robots.split(",") if r.strip()]
    except ValueError:
        raise ValueError(f"--robots: expected comma-separated integers, got {args.robots!r}") from None
    if not robots or min(robots) < 1:
        raise ValueError(f"--robots: expected positive integers, got {args.robots!r}")
    cells = [(s, k) for s in specs for k in robots]
    from .trials import make_policy

    for s, k in cells:  # fail before the sweep, not in every trial: a missing model file, bad options
        make_policy(s, k)
    return cells


def trial_specs(cells, trials: int, cycles: int, seed: int) -> list[TrialSpec]:
    return sorted(
        TrialSpec(policy=p, robots=k, trial=i, seed=trial_seed(seed, i), max_cycles=cycles)
        for p, k in cells
        for i in range(trials)
    )


def _cost_rank(spec: TrialSpec) -> tuple:
    """Expensive trials first, so the pool's last minutes are not spent on one long trial."""
    heavy = {"mi": 2, "two-stage": 2, "flocking": 0, "random": 0}.get(spec.policy.partition(":")[0], 1)
    return (-heavy * spec.robots, spec)


def run_sweep(
    specs: list[TrialSpec],
    out: Path,
    *,
    workers: int,
    backend: str = "process",
    address: str | None = None,
    progress: bool = True,
) -> dict:
    """Run the specs not yet finished in ``out``; return ``{"ran", "skipped", "errors"}``."""
    from tqdm import tqdm

    from .backends import run_local, run_ray

    store = TrialStore(out)
    todo = sorted((s for s in specs if not store.is_done(s)), key=_cost_rank)
    skipped = len(specs) - len(todo)
    it = run_ray(todo, workers, address) if backend == "ray" else run_local(todo, workers)
    errors = 0
    with tqdm(total=len(specs), initial=skipped, desc="trials", unit="trial", disable=not progress) as bar:
        for result in it:
            store.save(result)
            errors += "error" in result
            bar.update(1)
    return {"ran": len(todo), "skipped": skipped, "errors": errors}


def collect(specs: list[TrialSpec], out: Path) -> tuple[dict, dict]:
    """Rows of the finished trials grouped by (policy, K), and the errors."""
    store = TrialStore(out)
    cells: dict = {}
    errors: dict = {}
    for s in specs:
        rows = store.load_rows(s)
        if rows is not None:
            cells.setdefault((s.policy, s.robots), []).append(rows)
        else:
            err = store.load_error(s)
            if err is not None:
                errors.setdefault((s.policy, s.robots), []).append(
                    {"trial": s.trial, "seed": s.seed, "error": err["error"]}
                )
    return cells, errors


def write_outputs(specs: list[TrialSpec], out: Path, cycles: int, meta: dict) -> dict:
    """results.csv, summary.json, summary.md and the figures, from the trial files."""
    from slass_env.model.config import SLASSConfig

    from .plots import write_figures
    from .summary import markdown_table, summarise_cell

    cells, errors = collect(specs, out)
    max_k = max((k for _, k in cells), default=1)
    columns = columns_for(max_k)
    all_rows = [r for key in sorted(cells) for t in cells[key] for r in t]
    atomic_write_text(out / "results.csv", rows_to_csv(all_rows, columns))
    d_min = SLASSConfig().d_min
    summary = {"meta": meta, "cells": []}
    order = sorted(set(cells) | set(errors), key=lambda c: (c[1], c[0]))
    for policy, k in order:
        trials = cells.get((policy, k), [])
        stats = summarise_cell(trials, cycles, d_min) if trials else {"trials": 0}
        summary["cells"].append(
            {
                "policy": policy,
                "robots": k,
                "stats": stats,
                "errors": len(errors.get((policy, k), [])),
                "error_details": errors.get((policy, k), []),
            }
        )
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    ok = [c for c in summary["cells"] if c["stats"].get("trials")]
    md = [
        "# slass compare summary",
        "",
        f"{meta['trials']} trials per cell, {cycles} cycles, base seed {meta['seed']}; "
        "95 % bootstrap confidence intervals in brackets.",
        "",
        markdown_table({"cells": ok}),
        "",
    ]
    figures = write_figures(cells, out, cycles)
    md += [f"![{p.stem}]({p.name})" for p in figures]
    atomic_write_text(out / "summary.md", "\n".join(md) + "\n")
    summary["figures"] = [str(p) for p in figures]
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cells = grid_cells(args)
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    trials = 5 if args.quick else args.trials
    cycles = 500 if args.paper else args.cycles
    if args.paper:
        trials = 100
    out = Path(args.out)
    specs = trial_specs(cells, trials, cycles, args.seed)
    t0 = time.perf_counter()
    try:
        counts = run_sweep(
            specs, out, workers=args.workers, backend=args.backend, address=args.address, progress=not args.no_progress
        )
    except ValueError as e:
        parser.error(str(e))
    wall = time.perf_counter() - t0
    meta = {
        "command": "slass compare " + " ".join(argv if argv is not None else sys.argv[1:]),
        "trials": trials,
        "cycles": cycles,
        "seed": args.seed,
        "cells": cells,
        "workers": args.workers,
        "backend": args.backend,
        "python": platform.python_version(),
        "last_invocation_wall_s": round(wall, 1),
        **counts,
    }
    summary = write_outputs(specs, out, cycles, meta)
    from .summary import markdown_table

    print(markdown_table({"cells": [c for c in summary["cells"] if c["stats"].get("trials")]}))
    print(
        f"\n{counts['ran']} trials run, {counts['skipped']} already done, {counts['errors']} errors, "
        f"{wall:.0f} s; results in {out}/ (results.csv, summary.md, summary.json, figures)"
    )
    return 0
