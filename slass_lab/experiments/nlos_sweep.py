"""The MI controller under NLOS faults: success and final source error per (p, likelihood).

Every cell (NLOS probability p x the filters' likelihood) runs the same trials, trial i
with world seed :func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)`` (common random
numbers: the eq. (1) noise is the same in every cell, and a range that is NLOS at p is NLOS
at every larger p), on the paper's preset for K robots::

    python -m slass_lab.experiments.nlos_sweep --trials 50 --out results/nlos --workers 2

Trials are appended to ``OUT/trials.jsonl`` as they finish (a rerun skips those done);
``OUT/table.md`` gets the table: success rate with a 95 % percentile-bootstrap interval,
mean and median final source error (the belief's estimate against the truth at the
episode's end), mean cycles.
"""

from __future__ import annotations

import argparse

import numpy as np

from slass_env import SLASSConfig
from slass_env.argtypes import MAX_TRIALS, csv_list, finite_float, int_at_least, int_between
from slass_env.model.config import MAX_ROBOTS

from .summary import bootstrap_ci
from .sweep_log import in_trial_order, load_rows, output_dir, run_logged, sweep_key
from .trials import trial_seed


def run_one(robots: int, p: float, likelihood: str, trial: int, base_seed: int) -> dict:
    """One MI episode of the cell (p, likelihood); its result as a JSON-ready dict."""
    from policies import make
    from policies.rollout import run_episode
    from slass_env import SLASSConfig

    cfg = SLASSConfig.paper(robots, nlos_probability=p, likelihood=likelihood)
    seed = trial_seed(base_seed, trial)
    rec = run_episode(cfg, make("mi"), seed)
    return {
        "robots": robots,
        "p": p,
        "likelihood": likelihood,
        "trial": trial,
        "seed": seed,
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "final_error": float(rec.source_error[-1]),
    }


def table(rows: list[dict], probabilities: list[float], likelihoods: list[str]) -> str:
    """The markdown table of the cells, in sweep order."""
    out = [
        "| p | likelihood | trials | success | 95 % CI | final error mean (m) | median (m) | cycles |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in probabilities:
        for lik in likelihoods:
            cell = [r for r in rows if r["p"] == p and r["likelihood"] == lik]
            if not cell:
                continue
            s = np.array([r["success"] for r in cell], dtype=float)
            e = np.array([r["final_error"] for r in cell])
            c = np.array([r["cycles"] for r in cell])
            lo, hi = bootstrap_ci(s, np.mean)
            out.append(
                f"| {p:g} | {lik} | {len(cell)} | {100 * s.mean():.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] % "
                f"| {e.mean():.2f} | {np.median(e):.2f} | {c.mean():.0f} |"
            )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int_between(1, MAX_TRIALS), default=50)
    ap.add_argument("--out", default="results/nlos")
    ap.add_argument(
        "--workers", type=int_at_least(1), default=1, help="worker processes (the sweep's brief: 2 at most)"
    )
    ap.add_argument("--robots", type=int_between(1, MAX_ROBOTS), default=2)
    ap.add_argument("--probabilities", type=csv_list(finite_float), default="0,0.05,0.1,0.2")
    ap.add_argument("--likelihoods", type=csv_list(str), default="gaussian,robust")
    ap.add_argument("--base-seed", type=int_at_least(0), default=0)
    args = ap.parse_args(argv)
    try:  # every cell's config, checked before anything is written
        probabilities, likelihoods = args.probabilities, args.likelihoods
        for p in probabilities:
            for lik in likelihoods:
                SLASSConfig.paper(args.robots, nlos_probability=p, likelihood=lik)
    except ValueError as e:
        ap.error(f"--robots / --probabilities / --likelihoods: {e}")
    out = output_dir(ap, args.out)
    log = out / "trials.jsonl"
    key = sweep_key(base_seed=args.base_seed)
    rows = load_rows(log, key)
    done = {(r["robots"], r["p"], r["likelihood"], r["trial"]) for r in rows}
    jobs = [
        (args.robots, p, lik, i, args.base_seed)
        for i in range(args.trials)  # trial-major: every cell fills up at the same pace
        for p in probabilities
        for lik in likelihoods
        if (args.robots, p, lik, i) not in done
    ]
    rows = in_trial_order(rows + run_logged(run_one, jobs, log, args.workers, key))
    rows = [r for r in rows if r["robots"] == args.robots and r["trial"] < args.trials]
    md = table(rows, probabilities, likelihoods)
    (out / "table.md").write_text(f"MI, K = {args.robots}, paper preset, trials 0..{args.trials - 1}\n\n" + md)
    print(md)


if __name__ == "__main__":
    main()
