"""What a study is: its cells as trial specs, what a trial's rows become, its table and figure.

A :class:`Study` is a definition, not a runner: :mod:`.runner` runs every study on
``slass compare``'s machinery (content-hashed trial files, the sweep lock, resume, retries,
the local pool and Ray). A study's trials are :class:`~slass_lab.experiments.trials.TrialSpec`
like any compare trial's, with the config fields of its cell
(:attr:`TrialSpec.fields`, on :attr:`TrialSpec.preset`) and, when its table needs more than the
rows record, a trial measure (:mod:`slass_lab.experiments.measures`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..summary import bootstrap_ci
from ..trials import TrialSpec, policy_identity, trial_seed

#: Control cycles of a study's trial unless the study says otherwise (the paper's 500).
CYCLES = 500


@dataclass(frozen=True)
class StudyPlan:
    """The trials of one invocation, and what its head, table and figure read (``context``:
    the resolved arguments, e.g. the NLOS probabilities in the order given)."""

    specs: list[TrialSpec]
    context: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    """A study's definition.

    ``arguments(parser)`` adds its own flags (beyond the runner's ``--out``, ``--trials``,
    ``--seed``, ``--workers``, ``--backend``, ``--address``); ``plan(args)`` makes its trial
    specs (``ValueError`` naming the flag for a bad one: exit 2 before anything runs);
    ``record(spec, rows)`` makes one finished trial's record from its validated rows;
    ``table(records, plan)`` the markdown table of the records (in trial order);
    ``head(plan)`` the line above it in ``table.md``; ``figure(records, plan, out)`` writes
    its figure(s) into the folder ``out`` and returns their paths; ``seed`` is ``--seed``'s
    default.
    """

    name: str
    summary: str
    trials_help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    plan: Callable[[argparse.Namespace], StudyPlan]
    record: Callable[[TrialSpec, list[dict]], dict]
    table: Callable[[list[dict], StudyPlan], str]
    head: Callable[[StudyPlan], str]
    figure: Callable[[list[dict], StudyPlan, Path], list[Path]] | None = None
    #: The default of ``--seed`` (a study reported on held-out seeds gives its own).
    seed: int = 0


def cell_specs(
    policy: str,
    robots: int,
    trials: Sequence[int],
    base_seed: int,
    *,
    cycles: int = CYCLES,
    sources: Sequence[tuple[float, float] | None] | None = None,
    preset: str = "",
    fields: dict | None = None,
    measure: str = "",
) -> list[TrialSpec]:
    """The specs of one cell: trial i (of ``trials``) with world seed
    :func:`~slass_lab.experiments.trials.trial_seed` ``(base_seed, i)`` and source
    ``sources[i]`` (None: the config's). Builds and checks the policy for the cell's config
    (``ValueError`` / ``OSError``, e.g. an unknown policy or an agent trained for another K)."""
    built, policy_id = policy_identity(policy, robots)
    fields = dict(fields or {})
    specs = [
        TrialSpec(
            policy,
            robots,
            i,
            trial_seed(base_seed, i),
            cycles,
            source=None if sources is None else sources[i],
            policy_id=policy_id,
            preset=preset,
            fields=tuple(fields.items()),
            measure=measure,
        )
        for i in trials
    ]
    if specs:
        built.check(built.episode_config(specs[0].config))  # a bad config field raises here
    return specs


def outcome(spec: TrialSpec, rows: list[dict]) -> dict:
    """What every study records of a trial: its seed, success, cycles and final source error."""
    last = rows[-1]
    return {
        "trial": spec.trial,
        "seed": spec.seed,
        "success": bool(last["success"]),
        "cycles": int(last["cycles_to_finish"]),
        "final_error": float(last["source_error"]),
    }


def separation_violations(spec: TrialSpec, rows: list[dict]) -> int:
    """Cycles n >= 1 whose closest true pair is nearer than d_min."""
    d_min = spec.config.d_min
    return int(sum(r["min_separation"] < d_min for r in rows[1:]))


def mean_decision_ms(rows: list[dict]) -> float:
    """The trial's mean decision time (ms) over its cycles (a machine's measurement)."""
    times = [r["decision_ms"] for r in rows[1:]]
    return float(np.mean(times)) if times else 0.0


def in_trial_order(records: list[dict]) -> list[dict]:
    """``records`` sorted by their ``trial`` (stable), so that a cell's statistics (its
    bootstrap CI resamples records by index) do not depend on the order trials finished in."""
    return sorted(records, key=lambda r: r["trial"])


def success_rate(cell: Sequence[dict]) -> tuple[float, float, float]:
    """``(rate, low, high)`` in percent: the trials' success rate and its percentile-bootstrap 95 % CI."""
    s = np.array([r["success"] for r in cell], dtype=float)
    lo, hi = bootstrap_ci(s, np.mean)
    return 100 * s.mean(), 100 * lo, 100 * hi


def success_text(cell: Sequence[dict]) -> str:
    """``"95 % | [85, 100] %"``: two table columns."""
    rate, lo, hi = success_rate(cell)
    return f"{rate:.0f} % | [{lo:.0f}, {hi:.0f}] %"


def success_and_time_figure(
    series: dict[str, list[tuple[int, list[dict]]]], time_key: str, time_title: str, path: Path
) -> None:
    """Two panels against K, one line per series (``label -> [(K, trials), ...]``): success
    with its CI, and the mean of ``time_key`` (ms)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    for label, cells in series.items():
        if not cells:
            continue
        ks = [k for k, _ in cells]
        rates = np.array([success_rate(cell) for _, cell in cells])
        a.errorbar(ks, rates[:, 0], yerr=[rates[:, 0] - rates[:, 1], rates[:, 2] - rates[:, 0]],
                   marker="o", capsize=3, label=label)  # fmt: skip
        b.plot(ks, [np.mean([r[time_key] for r in cell]) for _, cell in cells], marker="o", label=label)
    a.set(xlabel="robots K", ylabel="success (%)", ylim=(0, 105), title="MI: success (95 % CI)")
    b.set(xlabel="robots K", ylabel="ms", title=time_title)
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fields_of(spec: TrialSpec) -> dict[str, Any]:
    """The config fields of a spec's cell, as a dict."""
    return dict(spec.fields)
