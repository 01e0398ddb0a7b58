"""Learned agents against the scripted policies: success, cycles, error, closeness and decision time.

The learned report of ``docs/learned-agents.md`` as a study: every policy of :func:`policies_for`
(the scripted :data:`SCRIPTED`, ``learned`` (the agent recommended for K) and the shipped
agents of :data:`MODELS`) for every K, on the paper's source and on random sources (trial i's
source of ``slass compare --source random``), trial i with world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``::

    slass study learned --robots 1,2,3 --trials 100 --workers 2 --out results/learned

The table is the report's (:func:`slass_lab.experiments.learned_report.summarise`): per
(source setting, group, K) the success rate (mean) and the IQM of the others, each with its
95 % two-level bootstrap CI over training seeds and trials; ``OUT/success_map_K<k>.png``
shows, for random sources, each trial's source coloured by the share of seeds that reached
it, and ``--runs DIR`` (training runs) adds the learning curves.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from slass_env.argtypes import csv_list, int_between

from ..grid import trial_sources
from ..learned_report import D_MIN, learning_curves, markdown, plot_curves, plot_success_maps, summarise
from ..trials import TrialSpec
from .base import CYCLES, Study, StudyPlan, cell_specs

DEFAULT_TRIALS = 100

#: The scripted policies every K is compared with.
SCRIPTED = ("mi", "flocking")

#: The shipped agents compared at each K, by name (``policies/learned/models/``), besides
#: ``learned``: renaming a shipped agent is one line here.
MODELS: dict[int, tuple[str, ...]] = {
    1: ("mi_imitation_K1", "mi_imitation_any_K"),
    2: ("mi_imitation_K2", "mi_imitation_any_K"),
    3: ("ppo_campaign_K3", "mi_imitation_any_K"),
}

#: The source settings: the paper's fixed source and trial i's random source.
SETTINGS = ("paper", "random")


def policies_for(robots: int) -> list[str]:
    """The policy specs of K = ``robots``: :data:`SCRIPTED`, ``learned``, then ``sb3:<model>``
    for each of :data:`MODELS` ``[robots]`` (the any-K agent beyond)."""
    models = MODELS.get(robots, ("mi_imitation_any_K",))
    return [*SCRIPTED, "learned", *(f"sb3:{m}" for m in models)]


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--robots", type=csv_list(int_between(1, 5)), default="1,2,3", help="comma-separated team sizes")
    ap.add_argument(
        "--settings", type=csv_list(str), default=",".join(SETTINGS), help=f"source settings of {list(SETTINGS)}"
    )
    ap.add_argument("--runs", default=None, help="a folder of training runs: adds their learning curves")


def plan(args: argparse.Namespace) -> StudyPlan:
    unknown = [s for s in args.settings if s not in SETTINGS]
    if unknown:
        raise ValueError(f"--settings: unknown {unknown}; known: {list(SETTINGS)}")
    if args.runs is not None and not Path(args.runs).is_dir():
        raise ValueError(f"--runs: {args.runs} is not a folder of training runs")
    trials = args.trials or DEFAULT_TRIALS
    specs = []
    for setting in args.settings:
        sources = trial_sources(None if setting == "paper" else "random", args.seed, trials, args.robots, CYCLES)
        for k in args.robots:
            for policy in policies_for(k):
                try:
                    specs += cell_specs(policy, k, range(trials), args.seed, sources=sources)
                except (ValueError, OSError) as e:
                    raise ValueError(f"--robots {k}: policy {policy!r}: {e}") from None
    context = {"robots": args.robots, "trials": trials, "seed": args.seed, "settings": args.settings}
    return StudyPlan(specs, {**context, "runs": args.runs})


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    """One trial as the report reads it from a compare ``results.csv``
    (:func:`slass_lab.experiments.learned_report.read_trials`)."""
    last = rows[-1]
    return {
        "setting": "paper" if spec.source is None else "random",
        "policy": spec.policy,
        "robots": spec.robots,
        "trial": spec.trial,
        "close": sum(int(math.isfinite(r["min_separation"]) and r["min_separation"] < D_MIN) for r in rows),
        "success": int(last["success"]),
        "cycles": int(last["cycles_to_finish"]),
        "error": float(last["source_error"]),
        "source": (float(last["source_x"]), float(last["source_y"])),
        "decision_ms": float(np.mean([r["decision_ms"] for r in rows])),
    }


def table(records: list[dict], plan: StudyPlan) -> str:
    rows = [
        row
        for setting in plan.context["settings"]
        for row in summarise([r for r in records if r["setting"] == setting], setting)
    ]
    return markdown(rows) + "\n"


def figure(records: list[dict], plan: StudyPlan, out: Path) -> list[Path]:
    runs = plan.context["runs"]
    written = plot_curves(learning_curves(Path(runs)), out) if runs else []
    random_trials = [r for r in records if r["setting"] == "random"]
    return written + (plot_success_maps(random_trials, out, "random sources") if random_trials else [])


STUDY = Study(
    name="learned",
    summary=__doc__.splitlines()[0],
    trials_help=f"trials per cell (default: {DEFAULT_TRIALS})",
    arguments=arguments,
    plan=plan,
    record=record,
    table=table,
    head=lambda p: (
        f"Learned agents and scripted policies, K = {', '.join(map(str, p.context['robots']))}, sources: "
        f"{', '.join(p.context['settings'])}, trials 0..{p.context['trials'] - 1} (base seed {p.context['seed']})"
    ),
    figure=figure,
)
