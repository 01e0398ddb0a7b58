"""Centralised vs decentralised SLASS: success, cycles, error, per-robot decision time and bytes.

Beyond the paper (its future work, :mod:`slass_env.belief.decentralised`,
:mod:`policies.mi.decentralised`). Every cell (K x mode) runs the MI controller on the same
trials: trial i with world seed :func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``, the
default config for K (the paper's source), in the modes of :data:`MODES`::

    python -m slass_lab.experiments.decentralised --workers 2 --out results/decentralised

Trials are appended to ``OUT/trials.jsonl`` as they finish (a rerun skips those done);
``OUT/table.md`` gets the table and ``OUT/decentralised.png`` the figure. Per-robot decision
time is the cycle's decision time divided by K (the robots decide one after the other);
bytes per robot per cycle are those of the messages a robot broadcasts
(:func:`slass_env.belief.decentralised.bytes_per_robot_cycle`); messages received per robot
per cycle are counted by the filters.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import MAX_TRIALS, csv_list, int_at_least, int_between
from slass_env.model.config import MAX_ROBOTS

from .sweep_log import in_trial_order, load_rows, output_dir, run_logged, sweep_key
from .sweep_report import success_and_time_figure, success_text
from .trials import trial_seed

#: The modes compared: name -> config fields.
MODES: dict[str, dict] = {
    "central": {},
    "decentralised": {"decentralised": True},
    "radius 30 m": {"decentralised": True, "communication_radius": 30.0},
    "dropout 0.3": {"decentralised": True, "message_dropout": 0.3},
}


def run_one(robots: int, mode: str, trial: int, base_seed: int) -> dict:
    """One MI episode of (K, mode); its result as a JSON-ready dict."""
    from policies import make
    from policies.rollout import make_env, run_episode
    from slass_env import SLASSConfig
    from slass_env.belief.decentralised import bytes_per_robot_cycle

    cfg = SLASSConfig(num_robots=robots, **MODES[mode])
    seed = trial_seed(base_seed, trial)
    policy = make("mi")
    env = make_env(cfg, policy)
    rec = run_episode(cfg, policy, seed, env=env)
    sep = np.asarray(rec.min_separation[1:], dtype=float)
    row = {
        "robots": robots,
        "mode": mode,
        "trial": trial,
        "seed": seed,
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "final_error": float(rec.source_error[-1]),
        "decision_ms_per_robot": float(1e3 * np.mean(rec.decision_time) / robots) if rec.decision_time else 0.0,
        "separation_violations": int(np.sum(sep < cfg.d_min)),
        "bytes_per_robot_cycle": 0,
        "received_per_robot_cycle": 0.0,
    }
    if cfg.decentralised:
        belief = env.unwrapped.core.batch.belief
        row["bytes_per_robot_cycle"] = bytes_per_robot_cycle(robots)
        row["received_per_robot_cycle"] = float(belief.received[0].mean() / max(int(belief.cycles[0]), 1))
        row["adoptions"] = int(belief.adoptions[0].sum())
        row["belief_mib_per_robot"] = float(_belief_bytes(belief.inner) / robots / 2**20)
    return row


def _belief_bytes(batch) -> int:
    """Bytes of a batched filter's state arrays (particles and weights)."""
    names = ("_robot_particles", "_source", "log_robot_weights", "log_source_weights", "_lin_robot", "_lin_source")
    return int(sum(getattr(batch, n).nbytes for n in names))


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


def figure(rows: list[dict], path: Path) -> None:
    """Success (with CIs) and per-robot decision time vs K, one line per mode."""
    series = {
        mode: [
            (k, [r for r in rows if r["robots"] == k and r["mode"] == mode])
            for k in sorted({r["robots"] for r in rows if r["mode"] == mode})
        ]
        for mode in MODES
    }
    success_and_time_figure(series, "decision_ms_per_robot", "decision time per robot", path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--robots", type=csv_list(int_between(1, MAX_ROBOTS)), default="2,3,5,10", help="comma-separated team sizes"
    )
    ap.add_argument(
        "--modes", type=csv_list(str), default=",".join(MODES), help=f"comma-separated modes of {list(MODES)}"
    )
    ap.add_argument("--trials", type=int_between(1, MAX_TRIALS), default=20)
    ap.add_argument("--out", default="results/decentralised")
    ap.add_argument(
        "--workers", type=int_at_least(1), default=1, help="worker processes (2 at most on a shared machine)"
    )
    ap.add_argument("--base-seed", type=int_at_least(0), default=0)
    args = ap.parse_args(argv)
    robots, modes = args.robots, args.modes
    unknown = [m for m in modes if m not in MODES]
    if unknown:
        ap.error(f"--modes: unknown {unknown}; known: {list(MODES)}")
    out = output_dir(ap, args.out)
    log = out / "trials.jsonl"
    key = sweep_key(base_seed=args.base_seed)
    rows = load_rows(log, key)
    done = {(r["robots"], r["mode"], r["trial"]) for r in rows}
    jobs = [
        (k, mode, i, args.base_seed)
        for i in range(args.trials)  # trial-major: every cell fills up at the same pace
        for k in sorted(robots, reverse=True)
        for mode in modes
        if (k, mode, i) not in done
    ]
    rows = in_trial_order(rows + run_logged(run_one, jobs, log, args.workers, key))
    rows = [r for r in rows if r["robots"] in robots and r["mode"] in modes and r["trial"] < args.trials]
    md = table(rows)
    (out / "table.md").write_text(f"MI, default config per K, paper's source, trials 0..{args.trials - 1}\n\n" + md)
    figure(rows, out / "decentralised.png")
    print(md)


if __name__ == "__main__":
    main()
