"""Recovery from a run-away source estimate: any policy, recovery off vs on.

Every cell (policy x ``source_recovery``) runs the same trials, trial i with world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``, on the paper's preset for K robots
(source at (100, 100), or ``--source random``: trial i's random source of ``slass
compare --source random`` with the same base seed), so the cells with recovery off are
``slass compare``'s trials. Policies are ``slass compare``'s specs (``mi``, ``flocking``,
``learned``, ``sb3:MODEL``)::

    python -m slass_lab.experiments.recovery_sweep --trials 100 --workers 2 --out results/recovery
    python -m slass_lab.experiments.recovery_sweep --robots 1 --policies mi,learned --source random \
        --out results/recovery_K1_random

Trials are appended to ``OUT/trials.jsonl`` as they finish (a rerun skips those done);
``OUT/table.md`` gets the table: success rate with a 95 % percentile-bootstrap interval,
the final source error's mean, 90th and 99th percentiles and maximum (the tail), and how
often recovery fired (episodes with a firing, and firings per episode).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import MAX_TRIALS, csv_list, int_at_least, int_between, source_arg
from slass_env.model.config import MAX_ROBOTS

from .grid import describe_source, trial_sources
from .identity import model_fingerprint
from .learned_report import RUN_NAME, agent_of
from .rl_stats import mean, seed_trial_bootstrap
from .summary import bootstrap_ci
from .sweep_log import in_trial_order, load_rows, output_dir, run_logged, sweep_key
from .trials import make_policy, model_of, split_sb3_option, trial_config, trial_seed

#: Control cycles of a trial (the paper's 500, as ``slass compare``'s default).
CYCLES = 500


def run_one(
    robots: int,
    policy: str,
    recovery: bool,
    trial: int,
    base_seed: int,
    source: tuple[float, float] | None = None,
    model_sha256: str | None = None,
) -> dict:
    """One episode of the cell (policy, recovery) with the trial's ``source`` (None: the
    paper's); its result as a JSON-ready dict (with the learned agent's model hash, so that
    a resumed sweep never reuses the trials of another model file)."""
    from policies.rollout import run_episode

    built = make_policy(policy, robots)
    cfg = built.episode_config(trial_config(robots, CYCLES, source).replace(source_recovery=recovery))
    seed = trial_seed(base_seed, trial)
    rec = run_episode(cfg, built, seed)
    return {
        "robots": robots,
        "policy": policy,
        "recovery": recovery,
        "trial": trial,
        "seed": seed,
        "source": None if source is None else list(source),
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "final_error": float(rec.source_error[-1]),
        "recoveries": int(rec.filter_health["recoveries"]),
        **({"model_sha256": model_sha256} if model_sha256 else {}),
    }


def _cell(row: dict) -> tuple:
    """(robots, policy, model hash, recovery, trial, world seed, source) of a logged trial
    (rows logged before ``--source`` have no source: the paper's, None; a scripted policy has
    no model hash)."""
    source = row.get("source")
    return (
        row["robots"],
        row["policy"],
        row.get("model_sha256"),
        row["recovery"],
        row["trial"],
        row["seed"],
        None if source is None else tuple(source),
    )


def _model_hash(policy: str, robots: int) -> str | None:
    """The content hash of the model file a learned-agent spec loads (None: a scripted policy)."""
    model = model_of(policy, robots)
    return None if model is None else model_fingerprint(model)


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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int_between(1, MAX_TRIALS), default=100)
    ap.add_argument("--out", default="results/recovery")
    ap.add_argument(
        "--workers", type=int_at_least(1), default=1, help="worker processes (2 at most on a shared machine)"
    )
    ap.add_argument("--robots", type=int_between(1, MAX_ROBOTS), default=2)
    ap.add_argument("--policies", type=csv_list(str, merge=True), default="mi,flocking")  # each policy once
    ap.add_argument("--base-seed", type=int_at_least(0), default=0)
    ap.add_argument(
        "--source",
        type=source_arg,
        default=None,
        help="X,Y (fixed) or 'random' (slass compare's trial sources); default: the paper's (100, 100)",
    )
    args = ap.parse_args(argv)
    policies = args.policies
    for policy in policies:  # a bad spec or a model that does not fit K: exit 2 before anything runs
        try:
            make_policy(policy, args.robots).check(trial_config(args.robots, CYCLES))
        except (ValueError, OSError) as e:
            ap.error(f"--policies {policy!r}: {e}")
    try:
        sources = trial_sources(args.source, args.base_seed, args.trials, [args.robots], CYCLES)
    except ValueError as e:
        ap.error(f"--source: {e}")
    out = output_dir(ap, args.out)
    log = out / "trials.jsonl"
    key = sweep_key(base_seed=args.base_seed)
    rows = load_rows(log, key)
    hashes = {policy: _model_hash(policy, args.robots) for policy in policies}
    done = {_cell(r) for r in rows}
    jobs = [
        (args.robots, policy, recovery, i, args.base_seed, sources[i], hashes[policy])
        for i in range(args.trials)  # trial-major: every cell fills up at the same pace
        for policy in policies
        for recovery in (False, True)
        if (args.robots, policy, hashes[policy], recovery, i, trial_seed(args.base_seed, i), sources[i]) not in done
    ]
    rows = in_trial_order(rows + run_logged(run_one, jobs, log, args.workers, key))
    # a log may hold other K, seeds, sources or model files: the table is this sweep's
    wanted = {
        (args.robots, policy, hashes[policy], recovery, i, trial_seed(args.base_seed, i), sources[i])
        for i in range(args.trials)
        for policy in policies
        for recovery in (False, True)
    }
    rows = [r for r in rows if _cell(r) in wanted]
    md = table(rows, policies)
    head = (
        f"K = {args.robots}, paper preset, source: {describe_source(args.source)}, trials 0..{args.trials - 1} "
        f"(base seed {args.base_seed})"
    )
    (out / "table.md").write_text(head + "\n\n" + md)
    print(md)


if __name__ == "__main__":
    main()
