"""One trial of the comparison grid: a policy spec, K, a trial index and its seed.

Common random numbers: trial i's seed depends only on the base seed and i, never on the
policy or K, so every policy meets the same world, measurement and control noise.
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import asdict, dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from slass_env.model.config import SLASSConfig

from .identity import IDENTITY_VERSION, config_identity, digest, model_fingerprint

if TYPE_CHECKING:
    from policies.base import Policy

#: Columns of the raw per-trial, per-cycle table, before the per-robot columns.
BASE_COLUMNS = (
    "policy",
    "robots",
    "trial",
    "seed",
    "max_cycles",
    "trial_id",
    "source_x",
    "source_y",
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
    """One trial of the grid. ``policy`` is a spec string: ``name`` or ``name:option``
    (``sb3:mi_imitation_K{K}``: the model name with K substituted; ``sb3:MODEL+project``: with the
    d_min projection). ``source`` is the trial's fixed
    source (``None``: the config's, the paper's (100, 100)); ``policy_id`` the canonical
    JSON of the policy's identity (:func:`policy_identity`), with a learned agent's model
    content hash."""

    policy: str
    robots: int
    trial: int
    seed: int
    max_cycles: int
    source: tuple[float, float] | None = None
    policy_id: str = ""
    #: The config the fields start from: ``""`` :func:`paper_config` (``slass compare``'s),
    #: ``"default"`` ``SLASSConfig(num_robots=K)`` (the documented defaults for every K).
    preset: str = ""
    #: Config fields set on the preset, as sorted ``(name, value)`` pairs (a study's cell:
    #: ``(("nlos_probability", 0.1),)``).
    fields: tuple[tuple[str, Any], ...] = ()
    #: The name of a trial measure of :data:`slass_lab.experiments.measures.MEASURES`: what
    #: the trial records beyond the rows of :data:`BASE_COLUMNS` (``""``: nothing more).
    measure: str = ""

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {PRESETS}, got {self.preset!r}")
        if self.measure:
            from .measures import MEASURES

            if self.measure not in MEASURES:
                raise ValueError(f"measure must be one of {sorted(MEASURES)} (or ''), got {self.measure!r}")
        object.__setattr__(self, "fields", tuple(sorted((str(k), v) for k, v in dict(self.fields).items())))

    @classmethod
    def from_dict(cls, d: dict) -> TrialSpec:
        src = d.get("source")
        fields = tuple((k, v) for k, v in d.get("fields", ()))
        return cls(**{**d, "source": None if src is None else (float(src[0]), float(src[1])), "fields": fields})

    @property
    def config(self) -> SLASSConfig:
        """The trial's full configuration."""
        return trial_config(self.robots, self.max_cycles, self.source, preset=self.preset, fields=dict(self.fields))

    @cached_property
    def identity(self) -> dict:
        """Everything that decides the trial's result (and the spec as written)."""
        return {
            "version": IDENTITY_VERSION,
            "policy": self.policy,
            "policy_id": json.loads(self.policy_id) if self.policy_id else None,
            "config": config_identity(self.config.to_dict()),
            "seed": self.seed,
            "max_cycles": self.max_cycles,
            "trial": self.trial,
            # the preset and fields are in the config; what the trial records beyond the base
            # rows only when there is more (a compare trial's identity is as it always was)
            **({"measure": self.measure} if self.measure else {}),
        }

    @cached_property
    def trial_id(self) -> str:
        """A hash of :attr:`identity`: the same for the same trial, different otherwise."""
        return digest(self.identity)

    @property
    def key(self) -> str:
        """The trial files' name: readable, and unique through :attr:`trial_id`."""
        safe = "".join(c if c.isalnum() or c in "-." else "-" for c in self.policy)[:40]
        return f"{safe}_K{self.robots}_t{self.trial:04d}_{self.trial_id}"

    def to_dict(self) -> dict:
        return asdict(self)


def trial_seed(base_seed: int, trial: int) -> int:
    """The world seed of trial ``trial``: the same for every policy and K."""
    return int(np.random.SeedSequence([int(base_seed), int(trial)]).generate_state(1, dtype=np.uint32)[0])


def split_spec(spec: str, robots: int) -> tuple[str, str]:
    """(policy name, option with ``{K}`` substituted) of a spec string."""
    name, _, option = spec.partition(":")
    return name, option.replace("{K}", str(robots))


#: ``sb3:MODEL+project``: the agent's directions through the d_min projection of eq. (12),
#: with MI's margin of 1 m; ``sb3:MODEL+project=M``: with a margin of M metres (the
#: shipped agents' own margins are in ``policies/learned/models/recommended.json``);
#: ``sb3:MODEL+approach``: with approach slots near the source (``SB3Policy(approach=True)``,
#: any team of two or more); ``sb3:MODEL+numpy``: the network on its NumPy path
#: (``SB3Policy(kernel=False)``, the readable reference of the compiled kernel, whose actions
#: agree with it to float32 rounding only: the evaluations made before the kernel replay
#: bit for bit with it). Suffixes combine: ``sb3:MODEL+project+approach``.
PROJECT_FLAG = "project"
APPROACH_FLAG = "approach"
NUMPY_FLAG = "numpy"
PROJECT_OPTIONS = {"project": True, "separation_margin": 1.0}
SB3_SUFFIXES = "'+project', '+project=M', '+approach', '+numpy'"


def _is_sb3_flag(flag: str) -> bool:
    return flag in (PROJECT_FLAG, APPROACH_FLAG, NUMPY_FLAG) or flag.startswith(PROJECT_FLAG + "=")


def split_sb3_option(option: str) -> tuple[str, str]:
    """(model, suffixes) of an sb3 spec's option: the ``+flag`` suffixes after the model
    (``""`` without any; a ``+`` inside a path or file name belongs to the model; an
    unknown suffix is kept, for :func:`sb3_option` to refuse)."""
    model, suffix = option, ""
    while True:
        head, plus, flag = model.rpartition("+")
        known = _is_sb3_flag(flag)
        if not plus or (not known and ("/" in flag or flag.endswith((".pt", ".zip", ".json")))):
            return model, suffix
        model, suffix = head, plus + flag + suffix
        if not known:
            return model, suffix


def sb3_option(option: str) -> tuple[str, dict]:
    """(model, SB3Policy options) of an sb3 spec's option: ``MODEL`` with any of the suffixes
    ``+project`` / ``+project=M`` (the projection, with margin M >= 0), ``+approach`` and
    ``+numpy`` (``kernel=False``)."""
    model, suffix = split_sb3_option(option)
    if not model:
        raise ValueError("policy spec 'sb3' needs a model: sb3:PATH_OR_NAME (e.g. sb3:mi_imitation_K{K})")
    options: dict = {}
    seen: set[str] = set()
    for part in suffix.split("+")[1:]:
        name, eq, value = part.partition("=")
        known = name in (PROJECT_FLAG, APPROACH_FLAG, NUMPY_FLAG)
        if not known or (eq and (name != PROJECT_FLAG or not value)) or name in seen:
            raise ValueError(
                f"policy spec sb3:{option}: the suffixes are {SB3_SUFFIXES}, each at most once; got '{suffix}'"
            )
        seen.add(name)
        if name == APPROACH_FLAG:
            options["approach"] = True
            continue
        if name == NUMPY_FLAG:
            options["kernel"] = False
            continue
        options.update(PROJECT_OPTIONS)
        if eq:
            try:
                margin = float(value)
            except ValueError:
                margin = -1.0
            if not margin >= 0 or not np.isfinite(margin):
                raise ValueError(f"policy spec sb3:{option}: the margin M of '+project=M' must be a number >= 0")
            options["separation_margin"] = margin
    return model, options


def make_policy(spec: str, robots: int) -> Policy:
    """Build the policy named by a spec string (see :class:`TrialSpec`)."""
    from policies import make

    name, option = split_spec(spec, robots)
    if name == "sb3":
        model, options = sb3_option(option)
        return make("sb3", model=model, **options)
    if name == "learned" and not option:
        return make("learned", num_robots=robots)  # the agent recommended for this K
    if option:
        raise ValueError(f"policy spec {spec!r}: only sb3 takes an option")
    return make(name)


def model_of(spec: str, robots: int) -> str | None:
    """The model file (path or shipped name) a learned-agent spec loads for K = ``robots``;
    None for a scripted policy."""
    name, option = split_spec(spec, robots)
    if name == "learned":
        from policies.learned.names import recommended_model

        return recommended_model(robots)
    return sb3_option(option)[0] if name == "sb3" else None


def policy_identity(spec: str, robots: int) -> tuple[Policy, str]:
    """(the policy, the canonical JSON of its identity): its name, its options (a model's
    content hash, never its path) and what :meth:`Policy.describe` reports."""
    policy = make_policy(spec, robots)
    name, _ = split_spec(spec, robots)
    model = model_of(spec, robots)
    options = {"model_sha256": model_fingerprint(model)} if model is not None else {}
    described = {k: v for k, v in policy.describe().items() if k != "path"}
    return policy, json.dumps({"name": name, "options": options, "describe": described}, sort_keys=True, default=str)


#: The presets a trial's config starts from (:attr:`TrialSpec.preset`).
PRESETS = ("", "default")


def paper_config(robots: int, max_cycles: int) -> SLASSConfig:
    """The paper's preset for K <= 3, the documented defaults beyond."""
    if robots in (1, 2, 3):
        return SLASSConfig.paper(robots, max_cycles=max_cycles)
    return SLASSConfig(num_robots=robots, max_cycles=max_cycles)


def trial_config(
    robots: int,
    max_cycles: int,
    source: tuple[float, float] | None = None,
    *,
    preset: str = "",
    fields: dict | None = None,
) -> SLASSConfig:
    """:func:`paper_config` (``preset="default"``: ``SLASSConfig(num_robots=robots)``), with
    the config ``fields`` given and the trial's fixed source when it has one."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {PRESETS}, got {preset!r}")
    config = paper_config(robots, max_cycles) if preset == "" else SLASSConfig(num_robots=robots, max_cycles=max_cycles)
    if fields:
        config = config.replace(**fields)
    return config if source is None else config.replace(source_position=tuple(source))


def _check_model_unchanged(spec: TrialSpec) -> None:
    """A learned agent's model file must be the one the sweep was planned with."""
    planned = json.loads(spec.policy_id).get("options", {}).get("model_sha256") if spec.policy_id else None
    if planned is None:
        return
    if model_fingerprint(cast(str, model_of(spec.policy, spec.robots))) != planned:  # a learned agent's
        raise ValueError(f"the model file of {spec.policy!r} changed after the sweep was planned")


def run_trial(spec: TrialSpec) -> dict:
    """Run one trial; return ``{"spec", "rows"}`` or ``{"spec", "error", "traceback"}``
    (never raises)."""
    try:
        from policies import run_episode

        config = spec.config
        policy = make_policy(spec.policy, spec.robots)
        _check_model_unchanged(spec)
        measure = None
        env = None
        if spec.measure:
            from policies.rollout import make_env

            from .measures import MEASURES

            measure = MEASURES[spec.measure]
            env = make_env(config, policy)  # the measure reads the episode's env (its belief)
        wall, cpu = time.perf_counter(), time.process_time()
        rec = run_episode(config, policy, spec.seed, env=env)
        timing = {"trial_wall_s": time.perf_counter() - wall, "trial_cpu_s": time.process_time() - cpu}
        rows = episode_rows(spec, rec, timing)
        if measure is not None:
            extra = measure.record(config, env, rec)
            rows = [{**row, **extra} for row in rows]
        return {"spec": spec, "rows": rows}
    except Exception as e:  # a failing trial is recorded, the sweep goes on
        return error_result(spec, f"{type(e).__name__}: {e}", traceback.format_exc())


def error_result(spec: TrialSpec, error: str, tb: str = "") -> dict:
    """The result of a trial that failed: its error line and traceback."""
    return {"spec": spec, "error": error, "traceback": tb}


def episode_rows(spec: TrialSpec, rec: Any, timing: dict | None = None) -> list[dict]:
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
            "trial_id": spec.trial_id,
            "source_x": float(rec.source_position[0]),
            "source_y": float(rec.source_position[1]),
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
