"""``slass study NAME``: run a study (:mod:`slass_lab.experiments.studies`) on ``slass compare``'s
machinery and write its table and figure.

The trials are compare trials (:class:`~slass_lab.experiments.trials.TrialSpec` with the
study's config fields and trial measure), so a study has every guarantee a comparison has:
each finished trial is written at once (atomically) to ``OUT/trials`` under a name that
hashes everything deciding its result (a trial file that fails validation is moved aside and
run again); one sweep at a time per ``--out`` (:class:`~slass_lab.experiments.lock.SweepLock`);
started again, the same command skips finished trials and retries failed ones; a worker
that dies costs only its trial (run again, up to three times); ``--backend ray`` runs the
trials as Ray tasks. Then ``OUT/table.md`` (a head line and the study's table),
``OUT/table.json`` (the same, and every trial's record) and the study's figure.

Exit codes: 0 every trial finished; 1 some trial failed (run again to retry) or an I/O error
stopped the sweep; 2 a usage or configuration error, or another sweep runs on ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from slass_env.argtypes import MAX_TRIALS, int_at_least, int_between

from ..compare import prepare_out, run_sweep
from ..lock import SweepLock, SweepLocked
from ..storage import TrialStore, atomic_write_text, report_io_error
from . import STUDIES
from .base import Study, StudyPlan, in_trial_order

PROG = "slass study"


def add_common(p: argparse.ArgumentParser, study: Study) -> None:
    """The runner's flags, the same for every study."""
    out = f"results/{study.name.replace('-', '_')}"
    p.add_argument("--out", default=out, help=f"output directory (default: {out})")
    p.add_argument("--trials", type=int_between(1, MAX_TRIALS), default=None, help=study.trials_help)
    p.add_argument(
        "--seed",
        type=int_at_least(0),
        default=study.seed,
        help=f"base seed; trial i's world seed derives from it (default: {study.seed})",
    )
    p.add_argument(
        "--workers",
        type=int_at_least(1),
        default=1,
        help="parallel workers; 1 runs the trials in this process (default: 1; 2 at most on a shared machine)",
    )
    p.add_argument(
        "--backend", choices=["process", "ray"], default="process", help="process: a local process pool; ray: Ray tasks"
    )
    p.add_argument("--address", default=None, help="Ray cluster address; needs --backend ray (default: a local Ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """The command's parser, and each study's (whose usage line its errors print)."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Run a study (cells x trials on slass compare's trial files, lock, resume, retries and "
        "backends) and write its table.md, table.json and figure into --out. Exit 0: all trials finished; 1: a "
        "trial failed (run again to retry it) or an I/O error; 2: a usage or configuration error, or another "
        "sweep runs on --out.",
    )
    p.add_argument("--list", action="store_true", help="list the studies and exit")
    sub = p.add_subparsers(dest="study", metavar="NAME", help=f"one of: {', '.join(STUDIES)}")
    subs = {}
    for name, study in STUDIES.items():
        sp = subs[name] = sub.add_parser(name, help=study.summary, description=study.summary)
        study.arguments(sp)
        add_common(sp, study)
    return p, subs


def records_of(study: Study, plan: StudyPlan, store: TrialStore) -> tuple[list[dict], int]:
    """The records of the plan's finished trials, in trial order, and how many have none."""
    records, missing = [], 0
    for spec in plan.specs:
        rows = store.load_rows(spec)
        if rows is None:
            missing += 1
        else:
            records.append(study.record(spec, rows))
    return in_trial_order(records), missing


def write_outputs(study: Study, plan: StudyPlan, out: Path, command: str) -> tuple[str, int, list[Path]]:
    """``table.md``, ``table.json`` and the figures from the trial files; (the markdown, failed
    trials, the figures)."""
    records, missing = records_of(study, plan, TrialStore(out))
    body = study.table(records, plan)
    md = study.head(plan) + "\n\n" + body
    atomic_write_text(out / "table.md", md)
    doc: dict[str, object] = {"study": study.name, "command": command, "head": study.head(plan), "table": body}
    doc |= {"trials": len(plan.specs), "failed_trials": missing, "records": records}
    atomic_write_text(out / "table.json", json.dumps(doc, indent=1, default=float) + "\n")
    figures = study.figure(records, plan, out) if study.figure is not None and records else []
    return md, missing, figures


def main(argv: list[str] | None = None) -> int:
    parser, subs = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    if args.list:
        if args.study is not None:
            parser.error("--list takes no study")
        for name, study in STUDIES.items():
            print(f"{name:18s} {study.summary}")
        return 0
    if args.study is None:
        parser.error("give a study NAME (slass study --list lists them)")
    study = STUDIES[args.study]
    sub = subs[args.study]
    command = f"{PROG} " + " ".join(argv)
    try:
        if args.address is not None and args.backend != "ray":
            raise ValueError("--address is a Ray cluster's address: it needs --backend ray")
        plan = study.plan(args)
        out = prepare_out(Path(args.out))
    except (ValueError, OSError) as e:
        sub.error(str(e))
    try:
        with SweepLock(out, command):
            counts = run_sweep(
                plan.specs,
                out,
                workers=args.workers,
                backend=args.backend,
                address=args.address,
                progress=not args.no_progress,
            )
            md, failed, figures = write_outputs(study, plan, out, command)
    except SweepLocked as e:
        sub.error(str(e))
    except OSError as e:
        return report_io_error(PROG, e, out)
    print(md)
    print(
        f"{counts['ran']} trials run ({counts['retried_failed']} retried after failing), {counts['skipped']} already "
        f"done, {failed} failed, {counts['rejected']} trial file(s) rejected; results in {out}{os.sep} "
        f"(table.md, table.json{''.join(', ' + f.name for f in figures)})"
    )
    if failed:
        print(f"{failed} trial(s) failed (records in {out}/trials/*.error.json): run the same command again to retry")
    return 1 if failed else 0
