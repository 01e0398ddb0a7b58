"""One trial of the comparison grid: a policy spec, K, a trial index and its seed.

Common random numbers: trial i's seed depends only on the base seed and i, never on the
policy or K, so every policy meets the same world, measurement and control noise.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import asdict, dataclass

import numpy as np

from slass_env.model.config import SLASSConfig

#: Columns of the raw per-trial, per-cycle table, before the per-robot columns.
BASE_COLUMNS = (
    "policy",
    "robots",
    "trial",
    "seed",
    "max_cycles",
    "cycle",
    "source_error",
    "min_separation",
    "decision_ms",
    "planned_feasible",
    "done",
    "success",
    "cycles_to_finish",
    "trial_wall_s",
    "trial_cpu_s",
)

#: Columns that are measurements of this machine, not results: they differ between runs.
TIMING_COLUMNS = ("decision_ms", "trial_wall_s", "trial_cpu_s")


@dataclass(frozen=True, order=True)
class TrialSpec:
    """One cell of the grid. ``policy`` is a spec string: ``name`` or ``name:option``
    (``sb3:ppo_K{K}``: the model name with K substituted)."""

    policy: str
    robots: int
    trial: int
    seed: int
    max_cycles: int

    @property
    def key(self) -> str:
        safe = self.policy.replace(":", "-").replace("/", "_").replace("{", "").replace("}", "")
        return f"{safe}_K{self.robots}_c{self.max_cycles}_t{self.trial:04d}_s{self.seed}"

    def to_dict(self) -> dict:
        return asdict(self)


def trial_seed(base_seed: int, trial: int) -> int:
    """The world seed of trial ``trial``: the same for every policy and K."""
    return int(np.random.SeedSequence([int(base_seed), int(trial)]).generate_state(1, dtype=np.uint32)[0])


def make_policy(spec: str, robots: int):
    """Build the policy named by a spec string (see :class:`TrialSpec`)."""
    from policies import make

    name, _, option = spec.partition(":")
    if name == "sb3":
        if not option:
            raise ValueError("policy spec 'sb3' needs a model: sb3:PATH_OR_NAME (e.g. sb3:ppo_K{K})")
        return make("sb3", path=option.replace("{K}", str(robots)))
    if option:
        raise ValueError(f"policy spec {spec!r}: only sb3 takes an option")
    return make(name)


def paper_config(robots: int, max_cycles: int) -> SLASSConfig:
    """The paper's preset for K <= 3, the documented defaults beyond."""
    if robots in (1, 2, 3):
        return SLASSConfig.paper(robots, max_cycles=max_cycles)
    return SLASSConfig(num_robots=robots, max_cycles=max_cycles)


def run_trial(spec: TrialSpec) -> dict:
    """Run one trial; return ``{"spec", "rows"}`` or ``{"spec", "error"}`` (never raises)."""
    try:
        from policies import run_episode

        config = paper_config(spec.robots, spec.max_cycles)
        policy = make_policy(spec.policy, spec.robots)
        wall, cpu = time.perf_counter(), time.process_time()
        rec = run_episode(config, policy, spec.seed)
        timing = {"trial_wall_s": time.perf_counter() - wall, "trial_cpu_s": time.process_time() - cpu}
        return {"spec": spec.to_dict(), "rows": episode_rows(spec, rec, timing)}
    except Exception as e:  # a failing trial is recorded, the sweep goes on
        return {"spec": spec.to_dict(), "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}


def episode_rows(spec: TrialSpec, rec, timing: dict | None = None) -> list[dict]:
    """One row per cycle n = 0..T (n = 0: after the first measurement, before any move)."""
    k = spec.robots
    rows = []
    t_end = len(rec.source_error) - 1
    for n in range(t_end + 1):
        row = {
            "policy": spec.policy,
            "robots": k,
            "trial": spec.trial,
            "seed": spec.seed,
            "max_cycles": spec.max_cycles,
            "cycle": n,
            "source_error": float(rec.source_error[n]),
            "min_separation": float(rec.min_separation[n]),
            "decision_ms": float(rec.decision_time[n - 1] * 1e3) if n > 0 else 0.0,
            "planned_feasible": int(rec.planned_feasible[n - 1]) if n > 0 else 1,
            "done": int(n == t_end),
            "success": int(rec.success),
            "cycles_to_finish": int(rec.cycles),
            **(timing or {}),
        }
        for r in range(k):
            row[f"distance_{r}"] = float(rec.distances[n][r])
            row[f"x_{r}"] = float(rec.true_positions[n][r][0])
            row[f"y_{r}"] = float(rec.true_positions[n][r][1])
        rows.append(row)
    return rows
