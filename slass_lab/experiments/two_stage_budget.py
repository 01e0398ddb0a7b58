"""The paper's Fig. 2b both ways: the two-stage benchmark with the RBPF's total or per-hypothesis source budget.

K = 2, the paper's preset and source; MI and flocking on the RBPF, the two-stage benchmark
with ``two_stage_budget="total"`` (M_r x M_s source particles, the default) and
``"per_hypothesis"`` (M_s, what the RBPF gives each robot hypothesis). Trial i has world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)`` for every policy::

    python -m slass_lab.experiments.two_stage_budget --trials 100 --workers 2 --out results/two_stage_budget

Trials are appended to ``OUT/trials.jsonl`` (a rerun skips those done); ``OUT/table.md``
gets the RMSE of the source estimate over the trials at a few cycles (a finished trial's
error held at its final value, as the paper's Fig. 2a-b) and the success rate;
``OUT/fig2b.png`` the RMSE curves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import MAX_TRIALS, int_at_least, int_between

from .sweep_log import in_trial_order, load_rows, output_dir, run_logged, sweep_key
from .sweep_report import success_rate
from .trials import trial_seed

#: The cells: name -> (policy, config fields).
CELLS: dict[str, tuple[str, dict]] = {
    "mi": ("mi", {}),
    "flocking": ("flocking", {}),
    "two-stage, total budget": ("two-stage", {"belief": "two_stage", "two_stage_budget": "total"}),
    "two-stage, per-hypothesis budget": ("two-stage", {"belief": "two_stage", "two_stage_budget": "per_hypothesis"}),
}

#: Cycles at which the table reports the RMSE.
CHECKPOINTS = (25, 50, 100, 150, 200, 300, 500)


def run_one(cell: str, trial: int, base_seed: int, max_cycles: int) -> dict:
    """One K = 2 episode of ``cell``; its per-cycle source error."""
    from policies import make
    from policies.rollout import run_episode
    from slass_env import SLASSConfig

    policy, fields = CELLS[cell]
    cfg = SLASSConfig.paper(2, max_cycles=max_cycles, **fields)
    seed = trial_seed(base_seed, trial)
    rec = run_episode(cfg, make(policy), seed)
    return {
        "cell": cell,
        "trial": trial,
        "seed": seed,
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "source_error": [float(e) for e in rec.source_error],
    }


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


def figure(rows: list[dict], max_cycles: int, path: Path) -> None:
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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int_between(1, MAX_TRIALS), default=100)
    ap.add_argument("--cycles", type=int_at_least(1), default=500)
    ap.add_argument("--out", default="results/two_stage_budget")
    ap.add_argument(
        "--workers", type=int_at_least(1), default=1, help="worker processes (2 at most on a shared machine)"
    )
    ap.add_argument("--base-seed", type=int_at_least(0), default=0)
    args = ap.parse_args(argv)
    if args.trials < 1 or args.cycles < 1:
        ap.error("--trials and --cycles must be positive")
    out = output_dir(ap, args.out)
    log = out / "trials.jsonl"
    key = sweep_key(base_seed=args.base_seed, cycles=args.cycles)
    rows = load_rows(log, key)
    done = {(r["cell"], r["trial"]) for r in rows}
    jobs = [
        (cell, i, args.base_seed, args.cycles) for i in range(args.trials) for cell in CELLS if (cell, i) not in done
    ]
    rows = in_trial_order(rows + run_logged(run_one, jobs, log, args.workers, key))
    rows = [r for r in rows if r["trial"] < args.trials]
    md = table(rows, args.cycles)
    (out / "table.md").write_text(f"K = 2, paper's preset and source, trials 0..{args.trials - 1}\n\n" + md)
    figure(rows, args.cycles, out / "fig2b.png")
    print(md)


if __name__ == "__main__":
    main()
