"""Centralised vs decentralised SLASS: success, cycles, error, per-robot decision time and bytes.

Beyond the paper (its future work, :mod:`slass_env.belief.decentralised`,
:mod:`policies.mi.decentralised`). Every cell (K x mode) runs the MI controller on the same
trials: trial i with world seed :func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``, the
default config for K (the paper's source), in the modes of :data:`MODES`::

    slass study decentralised --workers 2 --out results/decentralised

``OUT/table.md`` gets the table and ``OUT/decentralised.png`` the figure. Per-robot decision
time is the cycle's decision time divided by K (the robots decide one after the other);
bytes per robot per cycle are those of the messages a robot broadcasts
(:func:`slass_env.belief.decentralised.bytes_per_robot_cycle`); messages received per robot
per cycle are counted by the filters (the trial measure ``messages`` of
:mod:`slass_lab.experiments.measures`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from slass_env.argtypes import csv_list, int_between
from slass_env.model.config import MAX_ROBOTS

from ..trials import TrialSpec
from .base import (
    Study,
    StudyPlan,
    cell_specs,
    fields_of,
    mean_decision_ms,
    outcome,
    separation_violations,
    success_and_time_figure,
    success_text,
)

DEFAULT_TRIALS = 20

#: The modes compared: name -> config fields.
MODES: dict[str, dict] = {
    "central": {},
    "decentralised": {"decentralised": True},
    "radius 30 m": {"decentralised": True, "communication_radius": 30.0},
    "dropout 0.3": {"decentralised": True, "message_dropout": 0.3},
}


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--robots", type=csv_list(int_between(1, MAX_ROBOTS)), default="2,3,5,10", help="comma-separated team sizes"
    )
    ap.add_argument(
        "--modes", type=csv_list(str), default=",".join(MODES), help=f"comma-separated modes of {list(MODES)}"
    )


def plan(args: argparse.Namespace) -> StudyPlan:
    unknown = [m for m in args.modes if m not in MODES]
    if unknown:
        raise ValueError(f"--modes: unknown {unknown}; known: {list(MODES)}")
    trials = args.trials or DEFAULT_TRIALS
    specs = [
        s
        for k in sorted(args.robots, reverse=True)
        for mode in args.modes
        for s in cell_specs("mi", k, range(trials), args.seed, preset="default", fields=MODES[mode], measure="messages")
    ]
    return StudyPlan(specs, {"trials": trials})


def mode_of(spec: TrialSpec) -> str:
    fields = fields_of(spec)
    return next(name for name, f in MODES.items() if f == fields)


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    last = rows[-1]
    out = {
        "robots": spec.robots,
        "mode": mode_of(spec),
        **outcome(spec, rows),
        "decision_ms_per_robot": mean_decision_ms(rows) / spec.robots,
        "separation_violations": separation_violations(spec, rows),
        "bytes_per_robot_cycle": int(last["bytes_per_robot_cycle"]),
        "received_per_robot_cycle": float(last["received_per_robot_cycle"]),
    }
    if not math.isnan(last["adoptions"]):  # a decentralised filter's
        out["adoptions"] = int(last["adoptions"])
        out["belief_mib_per_robot"] = float(last["belief_mib_per_robot"])
    return out


def table(rows: list[dict]) -> str:
    """The markdown table, one row per (K, mode)."""
    out = [
        "| K | mode | trials | success | 95 % CI | cycles (successes) | final error (m) | decision / robot (ms) "
        "| bytes sent / robot / cycle | messages heard / robot / cycle | belief MiB / robot "
        "| cycles < d_min per trial |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in sorted({r["robots"] for r in rows}):
        for mode in MODES:
            cell = [r for r in rows if r["robots"] == k and r["mode"] == mode]
            if not cell:
                continue
            cyc = [r["cycles"] for r in cell if r["success"]]
            out.append(
                f"| {k} | {mode} | {len(cell)} | {success_text(cell)} "
                f"| {np.mean(cyc) if cyc else float('nan'):.0f} | {np.mean([r['final_error'] for r in cell]):.2f} "
                f"| {np.mean([r['decision_ms_per_robot'] for r in cell]):.1f} "
                f"| {cell[0]['bytes_per_robot_cycle'] or '-'} "
                f"| {np.mean([r['received_per_robot_cycle'] for r in cell]):.2f} "
                f"| {cell[0].get('belief_mib_per_robot', float('nan')):.2f} "
                f"| {np.mean([r['separation_violations'] for r in cell]):.1f} |"
            )
    return "\n".join(out) + "\n"


def figure(rows: list[dict], path: Path) -> Path:
    """Success (with CIs) and per-robot decision time vs K, one line per mode."""
    series = {
        mode: [
            (k, [r for r in rows if r["robots"] == k and r["mode"] == mode])
            for k in sorted({r["robots"] for r in rows if r["mode"] == mode})
        ]
        for mode in MODES
    }
    success_and_time_figure(series, "decision_ms_per_robot", "decision time per robot", path)
    return path


STUDY = Study(
    name="decentralised",
    summary=__doc__.splitlines()[0],
    trials_help=f"trials per cell (default: {DEFAULT_TRIALS})",
    arguments=arguments,
    plan=plan,
    record=record,
    table=lambda rows, p: table(rows),
    head=lambda p: f"MI, default config per K, paper's source, trials 0..{p.context['trials'] - 1}",
    figure=lambda rows, p, out: [figure(rows, out / "decentralised.png")],
)
