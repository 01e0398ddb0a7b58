"""The paper's Fig. 2b both ways: the two-stage benchmark with the RBPF's total or per-hypothesis source budget.

K = 2, the paper's preset and source; MI and flocking on the RBPF, the two-stage benchmark
with ``two_stage_budget="total"`` (M_r x M_s source particles, the default) and
``"per_hypothesis"`` (M_s, what the RBPF gives each robot hypothesis). Trial i has world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)`` for every policy::

    slass study two-stage-budget --trials 100 --workers 2 --out results/two_stage_budget

``OUT/table.md`` gets the RMSE of the source estimate over the trials at a few cycles (a
finished trial's error held at its final value, as the paper's Fig. 2a-b) and the success
rate; ``OUT/fig2b.png`` the RMSE curves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import int_at_least

from ..trials import TrialSpec
from .base import Study, StudyPlan, cell_specs, fields_of, outcome, success_rate

DEFAULT_TRIALS = 100

#: The cells: name -> (policy, config fields).
CELLS: dict[str, tuple[str, dict]] = {
    "mi": ("mi", {}),
    "flocking": ("flocking", {}),
    "two-stage, total budget": ("two-stage", {"belief": "two_stage", "two_stage_budget": "total"}),
    "two-stage, per-hypothesis budget": ("two-stage", {"belief": "two_stage", "two_stage_budget": "per_hypothesis"}),
}

#: Cycles at which the table reports the RMSE.
CHECKPOINTS = (25, 50, 100, 150, 200, 300, 500)


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--cycles", type=int_at_least(1), default=500, help="max control cycles (default: 500)")


def plan(args: argparse.Namespace) -> StudyPlan:
    trials = args.trials or DEFAULT_TRIALS
    specs = [
        s
        for policy, fields in CELLS.values()
        for s in cell_specs(policy, 2, range(trials), args.seed, cycles=args.cycles, fields=fields)
    ]
    return StudyPlan(specs, {"trials": trials, "cycles": args.cycles})


def cell_of(spec: TrialSpec) -> str:
    """The name of the cell a spec belongs to."""
    fields = fields_of(spec)
    return next(name for name, (policy, f) in CELLS.items() if policy == spec.policy and f == fields)


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    """The trial's outcome and its per-cycle source error."""
    out = outcome(spec, rows)
    del out["final_error"]
    return {"cell": cell_of(spec), **out, "source_error": [float(r["source_error"]) for r in rows]}


def rmse_curve(rows: list[dict], max_cycles: int) -> np.ndarray:
    """RMSE over the trials at cycles 0..max_cycles, a finished trial held at its final error."""
    err = np.array([np.pad(r["source_error"], (0, max_cycles + 1 - len(r["source_error"])), mode="edge") for r in rows])
    return np.sqrt(np.mean(err**2, axis=0))


def table(rows: list[dict], max_cycles: int) -> str:
    cps = [c for c in CHECKPOINTS if c <= max_cycles]
    out = [
        "| policy | trials | success | " + " | ".join(f"RMSE n = {c} (m)" for c in cps) + " |",
        "|---|---|---|" + "---|" * len(cps),
    ]
    for cell in CELLS:
        cell_rows = [r for r in rows if r["cell"] == cell]
        if not cell_rows:
            continue
        rate, lo, hi = success_rate(cell_rows)
        curve = rmse_curve(cell_rows, max_cycles)
        out.append(
            f"| {cell} | {len(cell_rows)} | {rate:.0f} % [{lo:.0f}, {hi:.0f}] | "
            + " | ".join(f"{curve[c]:.1f}" for c in cps)
            + " |"
        )
    return "\n".join(out) + "\n"


def figure(rows: list[dict], max_cycles: int, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for cell in CELLS:
        cell_rows = [r for r in rows if r["cell"] == cell]
        if cell_rows:
            ax.plot(rmse_curve(cell_rows, max_cycles), label=cell)
    ax.set(xlabel="cycle n", ylabel="RMSE of the source estimate (m)", yscale="log", title="K = 2 (Fig. 2b)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


STUDY = Study(
    name="two-stage-budget",
    summary=__doc__.splitlines()[0],
    trials_help=f"trials per cell (default: {DEFAULT_TRIALS})",
    arguments=arguments,
    plan=plan,
    record=record,
    table=lambda rows, p: table(rows, p.context["cycles"]),
    head=lambda p: f"K = 2, paper's preset and source, trials 0..{p.context['trials'] - 1}",
    figure=lambda rows, p, out: [figure(rows, p.context["cycles"], out / "fig2b.png")],
)
