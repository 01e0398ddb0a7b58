"""The MI controller under NLOS faults: success and final source error per (p, likelihood).

Every cell (NLOS probability p x the filters' likelihood) runs the same trials, trial i
with world seed :func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)`` (common random
numbers: the eq. (1) noise is the same in every cell, and a range that is NLOS at p is NLOS
at every larger p), on the paper's preset for K robots::

    slass study nlos --trials 50 --workers 2 --out results/nlos

``OUT/table.md`` gets the table: success rate with a 95 % percentile-bootstrap interval,
mean and median final source error (the belief's estimate against the truth at the
episode's end), mean cycles.
"""

from __future__ import annotations

import argparse

import numpy as np

from slass_env.argtypes import csv_list, finite_float, int_between
from slass_env.model.config import MAX_ROBOTS

from ..summary import bootstrap_ci
from ..trials import TrialSpec
from .base import Study, StudyPlan, cell_specs, fields_of, outcome

DEFAULT_TRIALS = 50


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--robots", type=int_between(1, MAX_ROBOTS), default=2, help="team size K (default: 2)")
    ap.add_argument(
        "--probabilities", type=csv_list(finite_float), default="0,0.05,0.1,0.2", help="NLOS probabilities p"
    )
    ap.add_argument("--likelihoods", type=csv_list(str), default="gaussian,robust", help="the filters' likelihoods")


def plan(args: argparse.Namespace) -> StudyPlan:
    trials = args.trials or DEFAULT_TRIALS
    specs = []
    try:  # every cell's config, checked before anything is written
        for p in args.probabilities:
            for lik in args.likelihoods:
                fields = {"nlos_probability": p, "likelihood": lik}
                specs += cell_specs("mi", args.robots, range(trials), args.seed, fields=fields)
    except ValueError as e:
        raise ValueError(f"--robots / --probabilities / --likelihoods: {e}") from None
    context = {"robots": args.robots, "trials": trials, "probabilities": args.probabilities}
    return StudyPlan(specs, {**context, "likelihoods": args.likelihoods})


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    f = fields_of(spec)
    return {"robots": spec.robots, "p": f["nlos_probability"], "likelihood": f["likelihood"], **outcome(spec, rows)}


def table(rows: list[dict], probabilities: list[float], likelihoods: list[str]) -> str:
    """The markdown table of the cells, in sweep order."""
    out = [
        "| p | likelihood | trials | success | 95 % CI | final error mean (m) | median (m) | cycles |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in probabilities:
        for lik in likelihoods:
            cell = [r for r in rows if r["p"] == p and r["likelihood"] == lik]
            if not cell:
                continue
            s = np.array([r["success"] for r in cell], dtype=float)
            e = np.array([r["final_error"] for r in cell])
            c = np.array([r["cycles"] for r in cell])
            lo, hi = bootstrap_ci(s, np.mean)
            out.append(
                f"| {p:g} | {lik} | {len(cell)} | {100 * s.mean():.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] % "
                f"| {e.mean():.2f} | {np.median(e):.2f} | {c.mean():.0f} |"
            )
    return "\n".join(out) + "\n"


STUDY = Study(
    name="nlos",
    summary=__doc__.splitlines()[0],
    trials_help=f"trials per cell (default: {DEFAULT_TRIALS})",
    arguments=arguments,
    plan=plan,
    record=record,
    table=lambda rows, p: table(rows, p.context["probabilities"], p.context["likelihoods"]),
    head=lambda p: f"MI, K = {p.context['robots']}, paper preset, trials 0..{p.context['trials'] - 1}",
)
