"""What a study's trial records beyond ``slass compare``'s rows: the trial measures, by name.

A :class:`~slass_lab.experiments.trials.TrialSpec` with ``measure=NAME`` runs as any trial
does, then :data:`MEASURES` ``[NAME]`` reads the finished episode (its record, and the env
it ran in) and adds its columns, one value per trial repeated on every row, to the trial's
file. The name is part of the trial's identity (:attr:`TrialSpec.identity`), so the trial
files stay named by everything that decides what they hold. A measure is looked up by name
in the worker that runs the trial: it lives here, not in the study that asks for it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from slass_env.model.config import SLASSConfig


@dataclass(frozen=True)
class Measure:
    """``columns`` (numbers, read back as floats), and ``record(config, env, rec)``: their
    values for the finished episode (``config``: the episode's, ``rec``: its
    :class:`policies.rollout.EpisodeRecord`)."""

    columns: tuple[str, ...]
    record: Callable[[SLASSConfig, Any, Any], dict]


def recoveries(config: SLASSConfig, env: Any, rec: Any) -> dict:
    """How often the filter's run-away recovery fired (``source_recovery``)."""
    return {"recoveries": int(rec.filter_health["recoveries"])}


def safety(config: SLASSConfig, env: Any, rec: Any) -> dict:
    """What the env's safety filter did (``separation="chance"``, :mod:`slass_env.task.safety`):
    robot-cycles whose control it changed, and those it held in place (0 and 0 otherwise)."""
    return {"safety_adjusted": int(rec.safety_adjusted), "safety_held": int(rec.safety_held)}


def _belief_bytes(batch: Any) -> int:
    """Bytes of a batched filter's state arrays (particles and weights)."""
    names = ("_robot_particles", "_source", "log_robot_weights", "log_source_weights", "_lin_robot", "_lin_source")
    return int(sum(getattr(batch, n).nbytes for n in names))


def messages(config: SLASSConfig, env: Any, rec: Any) -> dict:
    """Decentralised SLASS's traffic: bytes a robot broadcasts per cycle
    (:func:`slass_env.belief.decentralised.bytes_per_robot_cycle`), messages it heard per
    cycle, estimates adopted from neighbours, its filter's MiB; ``0`` / NaN for a central
    filter."""
    if not config.decentralised:
        return {
            "bytes_per_robot_cycle": 0,
            "received_per_robot_cycle": 0.0,
            "adoptions": float("nan"),
            "belief_mib_per_robot": float("nan"),
        }
    from slass_env.belief.decentralised import bytes_per_robot_cycle

    belief = env.unwrapped.core.batch.belief
    k = config.num_robots
    return {
        "bytes_per_robot_cycle": bytes_per_robot_cycle(k),
        "received_per_robot_cycle": float(belief.received[0].mean() / max(int(belief.cycles[0]), 1)),
        "adoptions": int(belief.adoptions[0].sum()),
        "belief_mib_per_robot": float(_belief_bytes(belief.inner) / k / 2**20),
    }


#: The trial measures, by the name a :class:`TrialSpec` gives.
MEASURES: dict[str, Measure] = {
    "recoveries": Measure(("recoveries",), recoveries),
    "safety": Measure(("safety_adjusted", "safety_held"), safety),
    "messages": Measure(
        ("bytes_per_robot_cycle", "received_per_robot_cycle", "adoptions", "belief_mib_per_robot"), messages
    ),
}
