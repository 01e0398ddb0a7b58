"""True separation of K = 1..10 robots under the paper's rule and under the chance constraint.

Beyond the paper. Each cell (policy x K x separation mode x source setting) runs one policy
(``mi``, ``learned``, ``flocking``, ``two-stage``) on the default config for K (the
team-size study's), with either ``separation="paper"`` (eq. 12 planned on the estimates,
the policy's own projection: the reproduction's behaviour) or ``separation="chance"`` (the
env's safety filter, :mod:`slass_env.task.safety`, over the same policy), on the paper's
source and on random sources (trial i's source the same for every K, policy and mode:
:func:`slass_lab.experiments.grid.trial_sources` with the largest K of the sweep), trial i
with world seed :func:`slass_lab.experiments.trials.trial_seed` ``(base_seed, i)``. The
default base seed, 3100, is held out: the filter was developed on seeds of base 0::

    nice slass study safety --robots 2,3,4,5,6,8,10 --secondary-trials 2 --secondary-robots 2,3,4 \\
        --workers 2 --out results/safety

The trials are planned trial-major (every cell fills up at the same pace, so a sweep stopped
early leaves a balanced grid). ``OUT/table.md`` gets the goals and every cell
(:mod:`.safety_report`), ``OUT/separation.png`` the figure. ``learned`` is the agent
recommended for K (``policies.make("learned", num_robots=K)``) up to K = 5 and the K = 4-5
recipe (the shared per-robot network ``mi_imitation_any_K`` with the projection and approach
slots, which runs any K) above. What the safety filter did per trial (robot-cycles adjusted
and held) is the trial measure ``safety`` of :mod:`slass_lab.experiments.measures`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slass_env.argtypes import MAX_TRIALS, csv_list, int_between
from slass_env.model.config import MAX_ROBOTS

from ..grid import trial_sources
from ..trials import TrialSpec
from .base import CYCLES, Study, StudyPlan, cell_specs, fields_of, mean_decision_ms, outcome, separation_violations
from .safety_report import figure, report

#: Trials per K: the issue's 20 up to K = 5 and 10 above.
DEFAULT_TRIALS = {k: 20 if k <= 5 else 10 for k in range(1, 11)}

#: The policies of the study and the two separation modes.
POLICIES = ("mi", "learned", "flocking", "two-stage")

#: The benchmarks, run on fewer trials when compute is short (``--secondary-trials``).
SECONDARY = ("flocking", "two-stage")
MODES = ("paper", "chance")

#: The held-out base seed of the report (the filter was developed on base seed 0).
HELD_OUT_SEED = 3100

#: Team sizes whose per-cycle true separation a trial's record keeps (the figure's).
SERIES_K = (4, 10)

#: The largest K with a recommended learned agent; above it, that K's recipe runs.
LEARNED_MAX_K = 5


def learned_spec(robots: int) -> str:
    """The compare policy spec of the study's ``learned`` agent for K = ``robots``."""
    if robots <= LEARNED_MAX_K:
        return "learned"
    from policies.learned.names import recommended_agent

    agent = recommended_agent(LEARNED_MAX_K)  # {"model", "project", "separation_margin", "approach"}
    flags = f"+project={agent['separation_margin']}" if agent.get("project") else ""
    flags += "+approach" if agent.get("approach") else ""
    return f"sb3:{agent['model']}{flags}"


def _one_of(flag: str, values: list[str], allowed: tuple[str, ...]) -> None:
    for v in values:
        if v not in allowed:
            raise ValueError(f"{flag}: {v!r} is not one of {list(allowed)}")


def arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--robots", type=csv_list(int_between(1, MAX_ROBOTS)), default="1,2,3,4,5,6,7,8,9,10",
        help="comma-separated team sizes (default: 1..10)",
    )  # fmt: skip
    ap.add_argument("--policies", type=csv_list(str), default=",".join(POLICIES), help=f"of {', '.join(POLICIES)}")
    ap.add_argument("--modes", type=csv_list(str), default=",".join(MODES), help=f"of {', '.join(MODES)}")
    ap.add_argument(
        "--secondary-trials", type=int_between(1, MAX_TRIALS), default=None,
        help=f"trials per K of {', '.join(SECONDARY)} at most (default: as the others)",
    )  # fmt: skip
    ap.add_argument(
        "--secondary-robots", type=csv_list(int_between(1, MAX_ROBOTS)), default=None,
        help=f"the team sizes of {', '.join(SECONDARY)} (default: --robots)",
    )  # fmt: skip


def plan(args: argparse.Namespace) -> StudyPlan:
    _one_of("--policies", args.policies, POLICIES)
    _one_of("--modes", args.modes, MODES)
    robots = sorted(set(args.robots), reverse=True)  # the slow cells first
    trials = {k: args.trials or DEFAULT_TRIALS.get(k, 10) for k in robots}
    sources = trial_sources("random", args.seed, max(trials.values()), [max(robots)], CYCLES)
    specs: list[TrialSpec] = []
    for k in robots:
        for policy in args.policies:
            n = trials[k]
            if policy in SECONDARY:
                if args.secondary_robots is not None and k not in args.secondary_robots:
                    continue
                if args.secondary_trials is not None:
                    n = min(n, args.secondary_trials)
            spec = learned_spec(k) if policy == "learned" else policy
            for mode in args.modes:
                fields = {} if mode == "paper" else {"separation": mode}  # the paper's mode: the default config
                for cell_sources in (None, sources):
                    try:
                        specs += cell_specs(
                            spec, k, range(n), args.seed, sources=cell_sources, preset="default", fields=fields,
                            measure="safety",
                        )  # fmt: skip
                    except (ValueError, OSError) as e:
                        raise ValueError(f"--policies {policy!r} at K = {k}: {e}") from None
    specs.sort(key=lambda s: s.trial)  # trial-major, stable: within a trial the slow cells first
    head = (
        f"Policies {', '.join(args.policies)}; separation {', '.join(args.modes)}; default config per K; "
        f"trials per K {trials} (paper's source + random sources, base seed {args.seed})"
    )
    return StudyPlan(specs, {"head": head})


def record(spec: TrialSpec, rows: list[dict]) -> dict:
    """A trial's record: the cell, success and cycles, the true violation cycles and smallest
    true separation (cycles n >= 1), what the safety filter did, and (K in :data:`SERIES_K`)
    the per-cycle smallest true separation."""
    k = spec.robots
    sep = np.array([r["min_separation"] for r in rows[1:]], dtype=float)
    rec = {
        "policy": "learned" if spec.policy == learned_spec(k) else spec.policy,
        "robots": k,
        "mode": fields_of(spec).get("separation", "paper"),
        "source": "paper" if spec.source is None else "random",
        **outcome(spec, rows),
        "stop_radius": spec.config.stop_radius,
        "d_min": spec.config.d_min,
        "violation_cycles": separation_violations(spec, rows) if k > 1 else 0,
        "min_separation": float(np.min(sep)) if k > 1 and sep.size else float("nan"),
        "decision_ms": mean_decision_ms(rows),
        "safety_adjusted": int(rows[-1]["safety_adjusted"]),
        "safety_held": int(rows[-1]["safety_held"]),
    }
    if k in SERIES_K:
        rec["separation_series"] = [round(float(s), 3) for s in sep]
    return rec


def _figure(records: list[dict], plan: StudyPlan, out: Path) -> list[Path]:
    path = out / "separation.png"
    figure(records, path)
    return [path]


STUDY = Study(
    name="safety",
    summary=__doc__.splitlines()[0],
    trials_help="trials per K and source setting (default: 20 up to K = 5, 10 above)",
    arguments=arguments,
    plan=plan,
    record=record,
    table=lambda records, p: report(records),
    head=lambda p: p.context["head"],
    figure=_figure,
    seed=HELD_OUT_SEED,
)
