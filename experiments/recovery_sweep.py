"""Recovery from a run-away source estimate: MI and flocking, recovery off vs on.

Every cell (policy x ``source_recovery``) runs the same trials, trial i with world seed
:func:`experiments.trials.trial_seed` ``(base_seed, i)``, on the paper's preset for K robots
(source at (100, 100))::

    python -m experiments.recovery_sweep --trials 100 --workers 2 --out results/recovery

Trials are appended to ``OUT/trials.jsonl`` as they finish (a rerun skips those done);
``OUT/table.md`` gets the table: success rate with a 95 % percentile-bootstrap interval,
the final source error's mean, 90th and 99th percentiles and maximum (the tail), and how
often recovery fired (episodes with a firing, and firings per episode).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .summary import bootstrap_ci
from .sweep_log import load_rows, run_logged
from .trials import trial_seed


def run_one(robots: int, policy: str, recovery: bool, trial: int, base_seed: int) -> dict:
    """One episode of the cell (policy, recovery); its result as a JSON-ready dict."""
    from policies import make
    from policies.rollout import run_episode
    from slass_env import SLASSConfig

    cfg = SLASSConfig.paper(robots, source_recovery=recovery)
    seed = trial_seed(base_seed, trial)
    rec = run_episode(cfg, make(policy), seed)
    return {
        "robots": robots,
        "policy": policy,
        "recovery": recovery,
        "trial": trial,
        "seed": seed,
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "final_error": float(rec.source_error[-1]),
        "recoveries": int(rec.filter_health["recoveries"]),
    }


def table(rows: list[dict], policies: list[str]) -> str:
    """The markdown table of the cells, in sweep order."""
    out = [
        "| policy | recovery | trials | success | 95 % CI | final error mean (m) | p90 (m) | p99 (m) | max (m) "
        "| episodes fired | firings / episode |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for policy in policies:
        for recovery in (False, True):
            cell = [r for r in rows if r["policy"] == policy and r["recovery"] == recovery]
            if not cell:
                continue
            s = np.array([r["success"] for r in cell], dtype=float)
            e = np.array([r["final_error"] for r in cell])
            f = np.array([r["recoveries"] for r in cell])
            lo, hi = bootstrap_ci(s, np.mean)
            p90, p99 = np.percentile(e, [90, 99])
            out.append(
                f"| {policy} | {'on' if recovery else 'off'} | {len(cell)} | {100 * s.mean():.0f} % "
                f"| [{100 * lo:.0f}, {100 * hi:.0f}] % | {e.mean():.2f} | {p90:.2f} | {p99:.2f} | {e.max():.2f} "
                f"| {int((f > 0).sum())} | {f.mean():.2f} |"
            )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--out", default="results/recovery")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (2 at most on a shared machine)")
    ap.add_argument("--robots", type=int, default=2)
    ap.add_argument("--policies", default="mi,flocking")
    ap.add_argument("--base-seed", type=int, default=0)
    args = ap.parse_args(argv)
    policies = args.policies.split(",")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "trials.jsonl"
    rows = load_rows(log)
    done = {(r["robots"], r["policy"], r["recovery"], r["trial"]) for r in rows}
    jobs = [
        (args.robots, policy, recovery, i, args.base_seed)
        for i in range(args.trials)  # trial-major: every cell fills up at the same pace
        for policy in policies
        for recovery in (False, True)
        if (args.robots, policy, recovery, i) not in done
    ]
    rows += run_logged(run_one, jobs, log, args.workers)
    rows = [r for r in rows if r["robots"] == args.robots and r["trial"] < args.trials]
    md = table(rows, policies)
    head = (
        f"K = {args.robots}, paper preset, source (100, 100), trials 0..{args.trials - 1} (base seed {args.base_seed})"
    )
    (out / "table.md").write_text(head + "\n\n" + md)
    print(md)


if __name__ == "__main__":
    main()
