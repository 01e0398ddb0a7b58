"""Teams of K = 1..10 robots: MI's success, cycles and decision time as the team grows.

Beyond the paper (K <= 3). Each K runs on the default config for K (particle counts of
:func:`slass_env.model.config.default_particles`, stop radius of
:func:`slass_env.model.scenario.default_stop_radius`, starts of
:func:`slass_env.model.scenario.default_starts`), on the paper's source and on random
sources (trial i's source is the same for every K: :func:`slass_lab.experiments.grid.trial_sources`
with the largest K of the sweep), trial i with world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``::

    python -m slass_lab.experiments.team_size --workers 2 --out results/team_size

Trials are appended to ``OUT/trials.jsonl`` as they finish (a rerun skips those done);
``OUT/table.md`` gets the table (success with a 95 % percentile-bootstrap interval, cycles
to finish of the successes, final source error, mean decision time, cycles with a true
separation below d_min) and ``OUT/team_size.png`` the figure.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from slass_env.argtypes import MAX_TRIALS, csv_list, int_at_least, int_between
from slass_env.model.config import MAX_ROBOTS

from .sweep_log import in_trial_order, load_rows, output_dir, run_logged, sweep_key
from .sweep_report import success_and_time_figure, success_text
from .trials import trial_seed

#: Trials per K: the issue's 20 up to K = 5 and 10 above.
DEFAULT_TRIALS = {k: 20 if k <= 5 else 10 for k in range(1, 11)}


def run_one(robots: int, source: str, position: tuple[float, float] | None, trial: int, base_seed: int) -> dict:
    """One MI episode of team size ``robots``; its result as a JSON-ready dict."""
    from policies import make
    from policies.rollout import run_episode
    from slass_env import SLASSConfig

    fields: dict[str, Any] = {} if position is None else {"source_position": position}
    cfg = SLASSConfig(num_robots=robots, **fields)
    seed = trial_seed(base_seed, trial)
    rec = run_episode(cfg, make("mi"), seed)
    sep = np.asarray(rec.min_separation[1:], dtype=float)
    return {
        "robots": robots,
        "source": source,
        "trial": trial,
        "seed": seed,
        "stop_radius": cfg.stop_radius,
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "final_error": float(rec.source_error[-1]),
        "decision_ms": float(1e3 * np.mean(rec.decision_time)) if rec.decision_time else 0.0,
        "separation_violations": int(np.sum(sep < cfg.d_min)),
        "largest_final_distance": float(np.max(rec.distances[-1])),
    }


def table(rows: list[dict]) -> str:
    """The markdown table, one row per (source, K)."""
    out = [
        "| source | K | stop radius (m) | trials | success | 95 % CI | cycles (successes) | final error (m) "
        "| decision (ms) | cycles < d_min per trial |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for source in ("paper", "random"):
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


def figure(rows: list[dict], path: Path) -> None:
    """Success rate and mean decision time vs K, one line per source setting."""
    series = {
        f"{source} source": [
            (k, [r for r in rows if r["robots"] == k and r["source"] == source])
            for k in sorted({r["robots"] for r in rows if r["source"] == source})
        ]
        for source in ("paper", "random")
    }
    success_and_time_figure(series, "decision_ms", "MI: mean decision time", path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--robots",
        type=csv_list(int_between(1, MAX_ROBOTS)),
        default="1,2,3,4,5,6,7,8,9,10",
        help="comma-separated team sizes",
    )
    ap.add_argument(
        "--trials",
        type=int_between(1, MAX_TRIALS),
        default=None,
        help="trials per K (default: 20 up to K = 5, 10 above)",
    )
    ap.add_argument("--out", default="results/team_size")
    ap.add_argument(
        "--workers", type=int_at_least(1), default=1, help="worker processes (2 at most on a shared machine)"
    )
    ap.add_argument("--base-seed", type=int_at_least(0), default=0)
    args = ap.parse_args(argv)
    robots = args.robots
    from .grid import trial_sources

    trials = {k: args.trials or DEFAULT_TRIALS.get(k, 10) for k in robots}
    sources = trial_sources("random", args.base_seed, max(trials.values()), [max(robots)], 500)
    out = output_dir(ap, args.out)
    log = out / "trials.jsonl"
    key = sweep_key(base_seed=args.base_seed)
    rows = load_rows(log, key)
    done = {(r["robots"], r["source"], r["trial"]) for r in rows}
    jobs = [
        (k, source, None if source == "paper" else sources[i], i, args.base_seed)
        for i in range(max(trials.values()))  # trial-major: every cell fills up at the same pace
        for k in sorted(robots, reverse=True)  # the slow cells first
        for source in ("paper", "random")
        if i < trials[k] and (k, source, i) not in done
    ]
    rows = in_trial_order(rows + run_logged(run_one, jobs, log, args.workers, key))
    rows = [r for r in rows if r["robots"] in trials and r["trial"] < trials[r["robots"]]]
    md = table(rows)
    head = f"MI, default config per K, trials per K {trials} (base seed {args.base_seed})"
    (out / "table.md").write_text(head + "\n\n" + md)
    figure(rows, out / "team_size.png")
    print(md)


if __name__ == "__main__":
    main()
