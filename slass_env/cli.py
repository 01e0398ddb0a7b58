"""The ``slass`` command: ``run``, ``compare``, ``train``, ``bench``.

Bad arguments exit with code 2 and a usage line (argparse); every subcommand has ``--help``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum`` (argparse turns the error into exit code 2)."""
    what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        return v

    parse.__name__ = what.replace(" ", "_")
    return parse


_positive_int = int_at_least(1)
_nonneg_int = int_at_least(0)


def build_parser() -> argparse.ArgumentParser:
    from policies.registry import available

    parser = argparse.ArgumentParser(prog="slass", description="Multi-robot RF simultaneous localization and source seeking.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,compare,train,bench}")

    run = sub.add_parser("run", help="one seeded episode of a policy, with a summary and a Fig. 1-style trajectory PNG",
                         description="Run one seeded episode of a policy and save its trajectory figure.")
    run.add_argument("--policy", default="mi", choices=available(), help="policy name (default: mi)")
    run.add_argument("--model", default=None, help="for --policy sb3: a model zip path or a shipped model name")
    run.add_argument("--robots", type=_positive_int, default=3, help="number of robots K (default: 3)")
    run.add_argument("--seed", type=_nonneg_int, default=0, help="episode seed (default: 0)")
    run.add_argument("--cycles", type=_positive_int, default=None, help="max control cycles (default: the paper's 500)")
    run.add_argument("--out", default="results/run", help="output directory (default: results/run)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(subparser=run)

    sub.add_parser("compare", help="seeded policy x robots x trials grid (the paper's Fig. 1-2); see slass compare --help",
                   add_help=False)
    sub.add_parser("train", help="train an RL baseline; see slass train --help", add_help=False)

    bench = sub.add_parser("bench", help="print filter, controller and env speed figures",
                           description="Benchmarks: RBPF update vs the reference, MI decision, env steps/s.")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    return parser


def cmd_run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import numpy as np
    from tqdm import tqdm

    from experiments.figures import trajectory_figure
    from policies import make, run_episode

    from .config import SLASSConfig

    options = {"path": args.model} if args.policy == "sb3" else {}
    if args.policy == "sb3" and not args.model:
        parser.error("--policy sb3 needs --model PATH_OR_NAME")
    try:
        policy = make(args.policy, **options)
        overrides = {} if args.cycles is None else {"max_cycles": args.cycles}
        config = SLASSConfig.paper(args.robots, **overrides) if args.robots <= 3 else SLASSConfig(num_robots=args.robots, **overrides)
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    out = Path(args.out)
    with tqdm(total=config.max_cycles, desc=f"{args.policy} K={args.robots} seed {args.seed}", unit="cycle",
              disable=args.no_progress) as bar:
        rec = run_episode(config, policy, args.seed, progress=bar.update)
    dt = np.asarray(rec.decision_time)
    summary = {
        "policy": rec.policy, "robots": args.robots, "seed": args.seed, "success": rec.success, "cycles": rec.cycles,
        "final_distances_m": [round(float(d), 3) for d in rec.distances[-1]],
        "final_source_error_m": round(float(rec.source_error[-1]), 3),
        "min_true_separation_m": round(float(np.min(rec.min_separation)), 3) if args.robots > 1 else None,
        "planned_infeasible_cycles": int(np.sum(~np.asarray(rec.planned_feasible, dtype=bool))),
        "mean_decision_ms": round(float(dt.mean() * 1e3), 3) if dt.size else 0.0,
        "filter": rec.filter_health,
    }
    fig = trajectory_figure([rec], out / f"trajectory_{args.policy}_K{args.robots}_seed{args.seed}.png")
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(out / "summary.json")
    status = f"reached the source in {rec.cycles} cycles" if rec.success else f"did not reach the source in {rec.cycles} cycles"
    print(f"{args.policy}, K={args.robots}, seed {args.seed}: {status}")
    print(f"  final distances to the source (m): {summary['final_distances_m']}")
    print(f"  final source estimate error (m):   {summary['final_source_error_m']}")
    if args.robots > 1:
        print(f"  smallest true separation (m):      {summary['min_true_separation_m']} (d_min = {config.d_min})")
    print(f"  mean decision time (ms):           {summary['mean_decision_ms']}")
    print(f"  trajectory figure: {fig}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    bench_dir = REPO_ROOT / "benchmarks"
    if not bench_dir.is_dir():
        print("slass bench: error: the benchmarks/ folder of the source tree is not there (install from a clone)",
              file=sys.stderr)
        return 2
    sys.path.insert(0, str(bench_dir))
    import bench_decision
    import bench_filter
    import bench_mi

    argv = ["--quick"] if args.quick else []
    bench_filter.main(argv)
    bench_mi.main(argv)
    bench_decision.main(argv)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # compare and train own their flags: hand them everything after the subcommand
    if argv and argv[0] == "compare":
        from experiments.compare import main as compare_main

        return compare_main(argv[1:])
    if argv and argv[0] == "train":
        from train.cli import main as train_main

        return train_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "run":
        return cmd_run(args, args.subparser)
    if args.command == "bench":
        return cmd_bench(args)
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
