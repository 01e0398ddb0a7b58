"""Teams of K = 1..10 robots: MI's success, cycles and decision time as the team grows.

Beyond the paper (K <= 3). Each K runs on the default config for K (particle counts of
:func:`slass_env.model.config.default_particles`, stop radius of
:func:`slass_env.model.scenario.default_stop_radius`, starts of
:func:`slass_env.model.scenario.default_starts`), on the paper's source and on random
sources (trial i's source is the same for every K: :func:`slass_lab.experiments.grid.trial_sources`
with the largest K of the sweep), trial i with world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``::

    slass study team-size --workers 2 --out results/team_size

``OUT/table.md`` gets the table (success with a 95 % percentile-bootstrap interval, cycles
to finish of the successes, final source error, mean decision time, cycles with a true
separation below d_min) and ``OUT/team_size.png`` the figure.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import csv_list, int_between
from slass_env.model.config import MAX_ROBOTS

from ..grid import trial_sources
from ..trials import TrialSpec
from .base import (
    CYCLES,
    Study,
    StudyPlan,
    cell_specs,
    mean_decision_ms,
    outcome,
    separation_violations,
    success_and_time_figure,
    success_text,
)

#: Trials per K: the issue's 20 up to K = 5 and 10 above.
DEFAULT_TRIALS = {k: 20 if k <= 5 else 10 for k in range(1, 11)}

#: The source settings: the paper's (100, 100) and trial i's random source.
SOURCES = ("paper", "random")


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--robots",
        type=csv_list(int_between(1, MAX_ROBOTS)),
        default="1,2,3,4,5,6,7,8,9,10",
        help="comma-separated team sizes",
    )


def plan(args: argparse.Namespace) -> StudyPlan:
    robots = args.robots
    trials = {k: args.trials or DEFAULT_TRIALS.get(k, 10) for k in robots}
    sources = trial_sources("random", args.seed, max(trials.values()), [max(robots)], CYCLES)
    specs = []
    for k in sorted(robots, reverse=True):  # the slow cells first
        n = range(trials[k])
        specs += cell_specs("mi", k, n, args.seed, preset="default")
        specs += cell_specs("mi", k, n, args.seed, preset="default", sources=sources)
    return StudyPlan(specs, {"trials": trials, "seed": args.seed})


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    return {
        "robots": spec.robots,
        "source": "paper" if spec.source is None else "random",
        **outcome(spec, rows),
        "stop_radius": spec.config.stop_radius,
        "decision_ms": mean_decision_ms(rows),
        "separation_violations": separation_violations(spec, rows),
        "largest_final_distance": max(rows[-1][f"distance_{r}"] for r in range(spec.robots)),
    }


def table(rows: list[dict]) -> str:
    """The markdown table, one row per (source, K)."""
    out = [
        "| source | K | stop radius (m) | trials | success | 95 % CI | cycles (successes) | final error (m) "
        "| decision (ms) | cycles < d_min per trial |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for source in SOURCES:
        for k in sorted({r["robots"] for r in rows}):
            cell = [r for r in rows if r["robots"] == k and r["source"] == source]
            if not cell:
                continue
            cyc = [r["cycles"] for r in cell if r["success"]]
            out.append(
                f"| {source} | {k} | {cell[0]['stop_radius']:g} | {len(cell)} | {success_text(cell)} "
                f"| {np.mean(cyc) if cyc else float('nan'):.0f} "
                f"| {np.mean([r['final_error'] for r in cell]):.2f} | {np.mean([r['decision_ms'] for r in cell]):.1f} "
                f"| {np.mean([r['separation_violations'] for r in cell]):.1f} |"
            )
    return "\n".join(out) + "\n"


def figure(rows: list[dict], path: Path) -> Path:
    """Success rate and mean decision time vs K, one line per source setting."""
    series = {
        f"{source} source": [
            (k, [r for r in rows if r["robots"] == k and r["source"] == source])
            for k in sorted({r["robots"] for r in rows if r["source"] == source})
        ]
        for source in SOURCES
    }
    success_and_time_figure(series, "decision_ms", "MI: mean decision time", path)
    return path


STUDY = Study(
    name="team-size",
    summary=__doc__.splitlines()[0],
    trials_help="trials per K (default: 20 up to K = 5, 10 above)",
    arguments=arguments,
    plan=plan,
    record=record,
    table=lambda rows, p: table(rows),
    head=lambda p: f"MI, default config per K, trials per K {p.context['trials']} (base seed {p.context['seed']})",
    figure=lambda rows, p, out: [figure(rows, out / "team_size.png")],
)
