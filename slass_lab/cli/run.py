"""``slass run``: one seeded episode of a policy, with a summary and a Fig. 1-style PNG."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from slass_env.argtypes import nonneg_int, positive_int, source_arg


def add_parser(sub: argparse._SubParsersAction) -> None:
    from policies.registry import available

    run = sub.add_parser(
        "run",
        help="one seeded episode of a policy, with a summary and a Fig. 1-style trajectory PNG",
        description="Run one seeded episode of a policy and save its trajectory figure.",
    )
    run.add_argument("--policy", default="mi", choices=available(), help="policy name (default: mi)")
    run.add_argument("--model", default=None, help="for --policy sb3: a shipped agent's name or a .pt path")
    run.add_argument("--robots", type=positive_int, default=3, help="number of robots K (default: 3)")
    run.add_argument("--seed", type=nonneg_int, default=0, help="episode seed (default: 0)")
    run.add_argument("--cycles", type=positive_int, default=None, help="max control cycles (default: the paper's 500)")
    run.add_argument(
        "--source",
        type=source_arg,
        default=None,
        help="source position: X,Y or 'random' (drawn from the seed); default: the paper's (100, 100)",
    )
    run.add_argument("--out", default="results/run", help="output directory (default: results/run)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(handler=lambda args: cmd_run(args, run))


def cmd_run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import numpy as np
    from tqdm import tqdm

    from policies import make, run_episode
    from slass_env import SLASSConfig
    from slass_lab.experiments.figures import trajectory_figure
    from slass_lab.experiments.folders import output_dir

    if args.policy == "sb3" and not args.model:
        parser.error("--policy sb3 needs --model PATH_OR_NAME")
    if args.policy != "sb3" and args.model:
        parser.error("--model goes with --policy sb3")
    options = {"model": args.model} if args.policy == "sb3" else {}
    if args.policy == "learned":
        options = {"num_robots": args.robots}  # the agent recommended for this K
    try:
        overrides = {} if args.cycles is None else {"max_cycles": args.cycles}
        if args.source is not None:
            overrides["source_position"] = args.source
        config = SLASSConfig(num_robots=args.robots, **overrides)
        policy = make(args.policy, **options)
        policy.check(config)
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    out = Path(args.out)
    made = [p for p in (out, *out.parents) if not p.exists()]  # the folders this run makes
    output_dir(parser, out, lock=False)  # refuse an unusable --out before the episode runs (one episode: no lock)
    try:
        with tqdm(
            total=config.max_cycles,
            desc=f"{args.policy} K={args.robots} seed {args.seed}",
            unit="cycle",
            disable=args.no_progress,
        ) as bar:
            rec = run_episode(config, policy, args.seed, progress=bar.update)
    except BaseException:  # interrupted or failed: the folders it made, still empty, go again
        for folder in made:
            try:
                folder.rmdir()
            except OSError:
                break
        raise
    dt = np.asarray(rec.decision_time)
    summary = {
        "policy": rec.policy,
        "robots": args.robots,
        "seed": args.seed,
        "success": rec.success,
        "cycles": rec.cycles,
        "source_position_m": [round(float(v), 3) for v in np.asarray(rec.source_position)],
        "final_distances_m": [round(float(d), 3) for d in rec.distances[-1]],
        "final_source_error_m": round(float(rec.source_error[-1]), 3),
        "min_true_separation_m": round(float(np.min(rec.min_separation)), 3) if args.robots > 1 else None,
        "planned_infeasible_cycles": int(np.sum(~np.asarray(rec.planned_feasible, dtype=bool))),
        "mean_decision_ms": round(float(dt.mean() * 1e3), 3) if dt.size else 0.0,
        "filter": rec.filter_health,
    }
    fig = trajectory_figure([rec], out / f"trajectory_{args.policy}_K{args.robots}_seed{args.seed}.png")
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f"summary.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(out / "summary.json")
    status = (
        f"reached the source in {rec.cycles} cycles"
        if rec.success
        else f"did not reach the source in {rec.cycles} cycles"
    )
    print(f"{args.policy}, K={args.robots}, seed {args.seed}: {status}")
    print(f"  source position (m):               {summary['source_position_m']}")
    print(f"  final distances to the source (m): {summary['final_distances_m']}")
    print(f"  final source estimate error (m):   {summary['final_source_error_m']}")
    if args.robots > 1:
        print(f"  smallest true separation (m):      {summary['min_true_separation_m']} (d_min = {config.d_min})")
    print(f"  mean decision time (ms):           {summary['mean_decision_ms']}")
    print(f"  trajectory figure: {fig}")
    return 0
