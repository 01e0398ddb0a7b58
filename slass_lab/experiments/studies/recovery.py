"""Recovery from a run-away source estimate: any policy, recovery off vs on.

Every cell (policy x ``source_recovery``) runs the same trials, trial i with world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``, on the paper's preset for K robots
(source at (100, 100), or ``--source random``: trial i's random source of ``slass
compare --source random`` with the same base seed), so the cells with recovery off are
``slass compare``'s trials. Policies are ``slass compare``'s specs (``mi``, ``flocking``,
``learned``, ``sb3:MODEL``)::

    slass study recovery --trials 100 --workers 2 --out results/recovery
    slass study recovery --robots 1 --policies mi,learned --source random --out results/recovery_K1_random

``OUT/table.md`` gets the table: success rate with a 95 % percentile-bootstrap interval,
the final source error's mean, 90th and 99th percentiles and maximum (the tail), and how
often recovery fired (episodes with a firing, and firings per episode; the trial measure
``recoveries`` of :mod:`slass_lab.experiments.measures`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import csv_list, int_between, source_arg
from slass_env.model.config import MAX_ROBOTS

from ..grid import describe_source, trial_sources
from ..learned_report import RUN_NAME, agent_of
from ..rl_stats import mean, seed_trial_bootstrap
from ..summary import bootstrap_ci
from ..trials import TrialSpec, split_sb3_option
from .base import CYCLES, Study, StudyPlan, cell_specs, fields_of, outcome

DEFAULT_TRIALS = 100


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--robots", type=int_between(1, MAX_ROBOTS), default=2, help="team size K (default: 2)")
    ap.add_argument(
        "--policies",
        type=csv_list(str, merge=True),
        default="mi,flocking",
        help="compare's policy specs, each once (default: mi,flocking)",
    )
    ap.add_argument(
        "--source",
        type=source_arg,
        default=None,
        help="X,Y (fixed) or 'random' (slass compare's trial sources); default: the paper's (100, 100)",
    )


def plan(args: argparse.Namespace) -> StudyPlan:
    trials = args.trials or DEFAULT_TRIALS
    try:
        sources = trial_sources(args.source, args.seed, trials, [args.robots], CYCLES)
    except ValueError as e:
        raise ValueError(f"--source: {e}") from None
    specs = []
    for policy in args.policies:  # a bad spec or a model that does not fit K: exit 2 before anything runs
        for recovery in (False, True):
            try:
                specs += cell_specs(
                    policy,
                    args.robots,
                    range(trials),
                    args.seed,
                    sources=sources,
                    fields={"source_recovery": recovery},
                    measure="recoveries",
                )
            except (ValueError, OSError) as e:
                raise ValueError(f"--policies {policy!r}: {e}") from None
    head = (
        f"K = {args.robots}, paper preset, source: {describe_source(args.source)}, trials 0..{trials - 1} "
        f"(base seed {args.seed})"
    )
    return StudyPlan(specs, {"policies": args.policies, "head": head})


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    return {
        "robots": spec.robots,
        "policy": spec.policy,
        "recovery": bool(fields_of(spec)["source_recovery"]),
        **outcome(spec, rows),
        "source": None if spec.source is None else list(spec.source),
        "recoveries": int(rows[-1]["recoveries"]),
    }


def _run_seeds(members: list[str]) -> list[str]:
    """The specs among ``members`` that name a training run's folder (``.../<group>_s<seed>/
    model.pt``), one per training seed: what the pooled rows pool (a shipped copy of a
    seed, or a second checkpoint of it, is not another seed)."""
    seen, out = set(), []
    for policy in members:
        name, _, option = policy.partition(":")
        path = Path(split_sb3_option(option)[0]) if name == "sb3" and option else None
        m = RUN_NAME.match(path.parent.name) if path is not None and path.suffix else None
        if m and m["seed"] not in seen:
            seen.add(m["seed"])
            out.append(policy)
    return out


def table(rows: list[dict], policies: list[str]) -> str:
    """The markdown table of the cells, in sweep order; then, for learned agents of one run
    group over several training seeds (``sb3:runs/v2/<group>_s<seed>/best_model.pt``), the
    pooled success rate with its two-level bootstrap CI over seeds and trials
    (:func:`slass_lab.experiments.rl_stats.seed_trial_bootstrap`)."""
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
    groups: dict[str, list[str]] = {}
    for policy in dict.fromkeys(policies):
        groups.setdefault(agent_of(policy)[0], []).append(policy)
    pooled = [
        "",
        "| run group (pooled over training seeds) | recovery | seeds | trials | success | 95 % CI (seeds and trials) |",
        "|---|---|---|---|---|---|",
    ]
    for group, members in groups.items():
        for recovery in (False, True):
            by_seed = [
                np.array([r["success"] for r in rows if r["policy"] == p and r["recovery"] == recovery], dtype=float)
                for p in _run_seeds(members)
            ]
            by_seed = [v for v in by_seed if v.size]
            if len(by_seed) < 2:
                continue
            point, lo, hi = seed_trial_bootstrap(by_seed, mean)
            pooled.append(
                f"| {group} | {'on' if recovery else 'off'} | {len(by_seed)} | {sum(v.size for v in by_seed)} "
                f"| {100 * point:.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] % |"
            )
    return "\n".join(out + (pooled if len(pooled) > 3 else [])) + "\n"


STUDY = Study(
    name="recovery",
    summary=__doc__.splitlines()[0],
    trials_help=f"trials per cell (default: {DEFAULT_TRIALS})",
    arguments=arguments,
    plan=plan,
    record=record,
    table=lambda rows, p: table(rows, p.context["policies"]),
    head=lambda p: p.context["head"],
)
