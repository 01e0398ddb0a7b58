"""True separation of K = 1..10 robots under the paper's rule and under the chance constraint.

Beyond the paper. Each trial runs one policy (``mi``, ``learned``, ``flocking``,
``two-stage``) on the default config for K (:mod:`slass_lab.experiments.team_size`'s), with either
``separation="paper"`` (eq. 12 planned on the estimates, the policy's own projection: the
reproduction's behaviour) or ``separation="chance"`` (the env's safety filter,
:mod:`slass_env.task.safety`, over the same policy), on the paper's source and on random
sources (trial i's source the same for every K, policy and mode), trial i with world seed
:func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``. The default base seed, 3100, is
held out: the filter was developed on seeds of base 0::

    nice python -m slass_lab.experiments.safety --workers 2 --out results/safety

Trials are appended to ``OUT/trials.jsonl`` as they finish (a rerun skips those done), in
trial-major order (every cell fills up at the same pace, so a sweep stopped early leaves a
balanced grid); ``OUT/table.md`` gets the table and ``OUT/separation.png`` the figure
(:mod:`slass_lab.experiments.safety_report`). ``learned`` is the agent recommended for K
(``policies.make("learned", num_robots=K)``) up to K = 5 and the K = 4-5 recipe (the shared
per-robot network ``mi_imitation_any_K`` with the projection and approach slots, which runs any
K) above.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

import numpy as np

from slass_env.argtypes import MAX_TRIALS, csv_list, int_at_least, int_between
from slass_env.model.config import MAX_ROBOTS

if TYPE_CHECKING:
    from policies.base import Policy

from .sweep_log import in_trial_order, load_rows, output_dir, run_logged, sweep_key
from .trials import trial_seed

#: Trials per K: the issue's 20 up to K = 5 and 10 above.
DEFAULT_TRIALS = {k: 20 if k <= 5 else 10 for k in range(1, 11)}

#: The policies of the study and the two separation modes.
POLICIES = ("mi", "learned", "flocking", "two-stage")

#: The benchmarks, run on fewer trials when compute is short (``--secondary-trials``).
SECONDARY = ("flocking", "two-stage")
MODES = ("paper", "chance")

#: The held-out base seed of the report (the filter was developed on base seed 0).
HELD_OUT_SEED = 3100

#: Team sizes whose per-cycle true separation is kept in the log (the figure's).
SERIES_K = (4, 10)


def make_study_policy(name: str, robots: int) -> Policy:
    """The study's policy ``name`` for K = ``robots`` (see the module doc for ``learned``)."""
    from policies import make

    if name != "learned":
        return make(name)
    if robots <= 5:
        return make("learned", num_robots=robots)
    from policies.learned.names import recommended_agent

    return make("sb3", **recommended_agent(5))


def run_one(
    policy: str, robots: int, mode: str, source: str, position: tuple[float, float] | None, trial: int, base_seed: int
) -> dict:
    """One episode; its result as a JSON-ready dict."""
    from policies.rollout import run_episode
    from slass_env import SLASSConfig

    fields: dict = {} if position is None else {"source_position": tuple(position)}
    if mode != "paper":  # the paper's mode is the default config, exactly
        fields["separation"] = mode
    cfg = SLASSConfig(num_robots=robots, **fields)
    seed = trial_seed(base_seed, trial)
    rec = run_episode(cfg, make_study_policy(policy, robots), seed)
    sep = np.asarray(rec.min_separation[1:], dtype=float)
    row = {
        "policy": policy,
        "robots": robots,
        "mode": mode,
        "source": source,
        "trial": trial,
        "seed": seed,
        "stop_radius": cfg.stop_radius,
        "d_min": cfg.d_min,
        "success": bool(rec.success),
        "cycles": int(rec.cycles),
        "violation_cycles": int(np.sum(sep < cfg.d_min)) if robots > 1 else 0,
        "min_separation": float(np.min(sep)) if robots > 1 and sep.size else float("nan"),
        "decision_ms": float(1e3 * np.mean(rec.decision_time)) if rec.decision_time else 0.0,
        "safety_adjusted": int(getattr(rec, "safety_adjusted", 0)),
        "safety_held": int(getattr(rec, "safety_held", 0)),
    }
    if robots in SERIES_K:
        row["separation_series"] = [round(float(s), 3) for s in sep]
    return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=csv_list(int_between(1, MAX_ROBOTS)), default="1,2,3,4,5,6,7,8,9,10")
    ap.add_argument("--policies", type=csv_list(str), default=",".join(POLICIES))
    ap.add_argument("--modes", type=csv_list(str), default=",".join(MODES))
    ap.add_argument("--trials", type=int_between(1, MAX_TRIALS), default=None, help="per K (default 20 / 10)")
    ap.add_argument(
        "--secondary-trials", type=int_between(1, MAX_TRIALS), default=None,
        help=f"trials per K of {', '.join(SECONDARY)} at most (default: as the others)",
    )  # fmt: skip
    ap.add_argument(
        "--secondary-robots", type=csv_list(int_between(1, MAX_ROBOTS)), default=None,
        help=f"the team sizes of {', '.join(SECONDARY)} (default: --robots)",
    )  # fmt: skip
    ap.add_argument("--out", default="results/safety")
    ap.add_argument("--workers", type=int_at_least(1), default=1)
    ap.add_argument("--base-seed", type=int_at_least(0), default=HELD_OUT_SEED)
    args = ap.parse_args(argv)
    for name in args.policies:
        if name not in POLICIES:
            ap.error(f"--policies: {name!r} is not one of {list(POLICIES)}")
    for mode in args.modes:
        if mode not in MODES:
            ap.error(f"--modes: {mode!r} is not one of {list(MODES)}")
    from .grid import trial_sources

    robots = args.robots
    trials = {k: args.trials or DEFAULT_TRIALS.get(k, 10) for k in robots}
    sources = trial_sources("random", args.base_seed, max(trials.values()), [max(robots)], 500)
    out = output_dir(ap, args.out)
    log = out / "trials.jsonl"
    key = sweep_key(base_seed=args.base_seed, study="safety")
    rows = load_rows(log, key)
    done = {(r["policy"], r["robots"], r["mode"], r["source"], r["trial"]) for r in rows}
    jobs = [
        (p, k, mode, source, None if source == "paper" else sources[i], i, args.base_seed)
        for i in range(max(trials.values()))  # trial-major: every cell fills up at the same pace
        for k in sorted(robots, reverse=True)  # the slow cells first
        for p in args.policies
        for mode in args.modes
        for source in ("paper", "random")
        if i < trials[k]
        and (p, k, mode, source, i) not in done
        and not (p in SECONDARY and args.secondary_trials is not None and i >= args.secondary_trials)
        and not (p in SECONDARY and args.secondary_robots is not None and k not in args.secondary_robots)
    ]
    rows = in_trial_order(rows + run_logged(run_one, jobs, log, args.workers, key))
    from .safety_report import write_report  # read when the trials are done

    write_report(rows, out)


if __name__ == "__main__":
    main()
