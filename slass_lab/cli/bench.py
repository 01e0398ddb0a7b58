"""``slass bench``: the speed and memory figures, measured side by side in one run."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="print filter, controller and env speed figures",
        description="Benchmarks: RBPF update vs the reference, MI objective and decision, learned vs MI decision, "
        "env steps/s, end-to-end training steps/s before and after the batched env.",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="fewer repetitions, without the fresh-process numba compile timings and the 0.1 release's training run",
    )
    p.set_defaults(handler=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    from slass_lab.benchmarks import bench_decision, bench_filter, bench_learned, bench_mi, bench_training, bench_vector

    argv = ["--quick"] if args.quick else []
    # --quick leaves out the fresh-process compile timings (each compiles every kernel anew: ~20-30 s)
    no_compile = ["--no-compile"] if args.quick else []
    if args.quick:
        print("(--quick: the first-call numba compile timings are left out; `slass bench` prints them)\n")
    bench_filter.main(argv)
    bench_mi.main(argv)
    bench_decision.main(argv + no_compile)
    bench_learned.main(argv)
    bench_vector.main(argv + no_compile)
    bench_training.main(argv)
    return 0
