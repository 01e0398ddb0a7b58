"""The record of a training run: what was run, where, with which libraries and commit, how
it was trained and evaluated, written as ``metadata.json`` beside the models and into each
agent's JSON (the safe format of :mod:`policies.learned.format`), and optionally shipped with
the agent into ``policies/learned/models/`` (:data:`policies.learned.names.MODELS_DIR`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from policies.learned import names as agent_names
from policies.learned.format import save_agent
from slass_env.model.config import SLASSConfig
from train.envs import eval_config, train_env_seed

REPO_ROOT = Path(__file__).resolve().parents[1]


def write_json(path: Path, data: Any, indent: int = 2) -> None:
    """``path`` written whole or not at all: a temporary file of this process, then a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=indent))
    os.replace(tmp, path)


RUN_LOCK = ".train.lock"


def lock_run(run_dir: Path) -> Any:
    """Make ``run_dir`` and lock it for this trainer (an open file: the lock lasts until it is
    closed or the process ends); ``ValueError`` when another trainer holds it, so that a run is
    never trained twice at once (a campaign's, or one started by hand)."""
    import fcntl

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    f = open(run_dir / RUN_LOCK, "w")  # noqa: SIM115 - held open on purpose
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise ValueError(
            f"{run_dir}: another slass train is training this run now (it holds {run_dir / RUN_LOCK}); "
            "wait for it to finish or use another --run-name"
        ) from None
    return f


def save_atomically(save: Any, path: Path) -> None:
    """``save(tmp)`` then ``tmp -> path``: ``path`` is whole or absent, whenever a kill comes."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    save(str(tmp))
    written = tmp if tmp.exists() else Path(str(tmp) + path.suffix)  # SB3 may append the suffix again
    written.replace(path)


def read_json_object(path: Path, what: str) -> dict:
    """A JSON object from ``path``, or a ``ValueError`` naming the file (``what`` says what it is):
    unreadable, truncated, or not an object."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{what} {path} is unreadable ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{what} {path} must hold a JSON object, got {type(data).__name__}")
    return data


def git_commit() -> dict:
    """``git rev-parse HEAD`` of the source tree, and whether the tree had changes."""

    def run(*cmd):
        try:
            return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = run("git", "rev-parse", "HEAD") or None
    dirty = bool(run("git", "status", "--porcelain", "--untracked-files=no")) if commit else None
    return {"git_commit": commit, "git_dirty": dirty}


def library_versions() -> dict:
    """Versions of Python and of the libraries a model depends on (None: not installed)."""
    import importlib.metadata as md

    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in ("numpy", "torch", "stable_baselines3", "gymnasium", "pettingzoo", "supersuit", "scipy"):
        try:
            out[pkg] = md.version(pkg.replace("_", "-"))
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def run_metadata(
    args: Any,
    *,
    name: str,
    algo: str,
    route: str,
    model: Any,
    config: SLASSConfig,
    eval_cb: Any,
    shipped: str,
    command: str,
    argv: list[str] | None,
    seconds: tuple[float, float],
) -> dict:
    """The run record: command, machine, libraries, commit, seeds, configs, rewards, evaluations.

    ``name`` is the run's (or the shipped agent's) name; ``shipped`` is ``"best"`` or
    ``"final"``; ``seconds`` is ``(total, training)`` wall time.
    """
    total_seconds, train_seconds = seconds
    return {
        "name": name,
        "algorithm": algo,
        "route": route,
        "num_robots": args.num_robots,
        "command": command,
        "argv": list(argv) if argv is not None else sys.argv[1:],
        "total_timesteps": int(model.num_timesteps),
        "timesteps_meaning": (
            "agent-steps (K per control cycle; SuperSuit counts each robot)"
            if route == "shared"
            else "control cycles (env steps)"
        ),
        "wall_time_s": round(total_seconds, 1),
        "train_wall_time_s": round(train_seconds, 1),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "torch_threads": 1,
            "note": "shared 2-core machine, one env process",
        },
        "libraries": library_versions(),
        **git_commit(),
        "seed": args.seed,
        "train_env_seeds": [train_env_seed(args.seed, i) for i in range(min(getattr(args, "num_envs", 1), 1000))],
        "eval_seeds": {s.name: [s.seeds[0], s.seeds[-1]] for s in (eval_cb.eval_sets if eval_cb else [])},
        "train_config": _jsonable(dataclasses.asdict(args)),
        "train_env_config": config.to_dict(),
        "source_randomisation": (
            {"paper_source_fraction": args.paper_source_fraction, "source_min_distance_m": args.source_min_distance}
            if args.randomize_source
            else None
        ),
        "reward": {
            "reward_progress": config.reward_progress,
            "reward_success": config.reward_success,
            "reward_separation": config.reward_separation,
            "reward_time": config.reward_time,
            "reward_estimate": config.reward_estimate,
            "reward_sharing": getattr(args, "reward_sharing", "team"),
        },
        "eval_config": eval_config(args).to_dict(),
        "eval_history": eval_cb.history if eval_cb else [],
        "final_eval": eval_cb.history[-1] if eval_cb and eval_cb.history else None,
        "best_timestep": eval_cb.best_timestep if eval_cb else None,
        "shipped_checkpoint": shipped,
        "observation_shape": list(model.observation_space.shape),
        "action_shape": list(model.action_space.shape),
    }


def write_record(run_dir: Path, model: Any, metadata: dict, best_state: dict | None, ship_as: str | None) -> Path:
    """Write the run record ``run_dir/metadata.json`` and the agents in the safe format of
    :mod:`policies.learned.format`: ``final_model.pt`` and, after an evaluation, ``best_model.pt``
    (the weights of ``best_state``), each with its JSON (the record, the network, the weights'
    sha256). With ``ship_as``, copy the shipped one (``metadata["shipped_checkpoint"]``) to
    ``MODELS_DIR/<ship_as>.pt/.json``. Returns the path of the shipped agent."""
    (run_dir / "metadata.json").write_text(json.dumps(metadata, indent=2))
    route = metadata["route"]
    agents = {"final": save_agent(model, run_dir / "final_model.pt", {**metadata, "checkpoint": "final"}, route)}
    if best_state is not None:
        best = {**metadata, "checkpoint": "best"}
        agents["best"] = save_agent(model, run_dir / "best_model.pt", best, route, state_dict=best_state)
    chosen = agents[metadata["shipped_checkpoint"]]
    if not ship_as:
        return chosen
    target = agent_names.MODELS_DIR / f"{ship_as}.pt"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(chosen, target)  # the bytes the JSON's sha256 names
    shutil.copyfile(chosen.with_suffix(".json"), target.with_suffix(".json"))
    return target
