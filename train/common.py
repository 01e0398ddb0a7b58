"""What the three training scripts share: flags from a dataclass, seeding, the training envs
(with optional source randomisation), callbacks (tqdm progress, checkpoints, seeded
evaluation), and the run record (model zip + metadata JSON, optionally shipped into
``policies/models/``).

Seeds. A run of seed ``s`` seeds Python, NumPy and torch with ``s``
(``stable_baselines3.common.utils.set_random_seed``), and training env ``i`` with
:func:`train_env_seed` ``= 2_000_000 + 1000 s + i`` once (later episodes continue that env's
stream). Evaluation episodes use the fixed seeds :func:`eval_seeds` ``= 1_000_000 + j``, the
same at every evaluation and for every run, never used for training; reports of shipped
models use seeds ``0 .. N-1``, used by neither.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import shutil
import subprocess
import sys
import time
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from slass_env.envs.gym_env import SLASSEnv
from slass_env.envs.pz_env import SLASSParallelEnv
from slass_env.model.config import SLASSConfig

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "policies" / "models"

EVAL_SEED_BASE = 1_000_000
TRAIN_SEED_BASE = 2_000_000


def arg(default: Any, help: str, choices: tuple | None = None) -> Any:
    """A dataclass field with its one-line doc (shown by ``--help``) and optional choices."""
    return field(default=default, metadata={"help": help, "choices": choices})


# ---------------------------------------------------------------------- flags from a dataclass
def _unwrap_optional(tp):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _optional(conv: Callable) -> Callable:
    def parse(text: str):
        return None if text.lower() in ("none", "null", "") else conv(text)

    parse.__name__ = getattr(conv, "__name__", "value")
    return parse


def build_parser(cls, prog: str, description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser with one ``--flag-name`` per field of dataclass ``cls``."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, optional = _unwrap_optional(hints[f.name])
        flag = "--" + f.name.replace("_", "-")
        help_ = f.metadata.get("help", "")
        default = f.default
        if tp is bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default, help=help_)
            continue
        nargs = None
        if typing.get_origin(tp) in (tuple, list):
            nargs = "+"
            tp = typing.get_args(tp)[0]
        conv = _optional(tp) if optional else tp
        choices = f.metadata.get("choices")
        parser.add_argument(
            flag,
            dest=f.name,
            type=conv,
            nargs=nargs,
            default=default,
            choices=choices,
            metavar=None if choices else f.name.upper(),
            help=help_,
        )
    return parser


#: Ranges of the numeric flags shared by the training scripts: (low, high, low inclusive?).
#: A value outside is rejected by the parser (exit code 2, usage line) before anything runs.
FLAG_RANGES = {
    "seed": (0, None, True),
    "total_timesteps": (1, None, True),
    "checkpoint_freq": (0, None, True),
    "num_robots": (1, None, True),
    "num_robot_particles": (1, None, True),
    "num_source_particles": (1, None, True),
    "max_cycles": (1, None, True),
    "eval_freq": (0, None, True),
    "n_eval_episodes": (0, None, True),
    "n_eval_random_source": (0, None, True),
    "eval_num_robot_particles": (1, None, True),
    "eval_num_source_particles": (1, None, True),
    "paper_source_fraction": (0.0, 1.0, True),
    "source_min_distance": (0.0, None, True),
    "n_envs": (1, 1000, True),
    "learning_rate": (0.0, None, False),
    "n_steps": (1, None, True),
    "batch_size": (1, None, True),
    "n_epochs": (1, None, True),
    "gamma": (0.0, 1.0, False),
    "gae_lambda": (0.0, 1.0, False),
    "clip_range": (0.0, None, False),
    "ent_coef": (0.0, None, True),
    "vf_coef": (0.0, None, True),
    "max_grad_norm": (0.0, None, False),
    "buffer_size": (1, None, True),
    "learning_starts": (0, None, True),
    "tau": (0.0, 1.0, False),
    "train_freq": (1, None, True),
    "gradient_steps": (1, None, True),
    "net_arch": (1, None, True),
}


def check_ranges(args) -> None:
    """``ValueError`` naming the flag when a value is outside :data:`FLAG_RANGES` or not finite."""
    for name, (low, high, inclusive) in FLAG_RANGES.items():
        value = getattr(args, name, None)
        if value is None or isinstance(value, str):
            continue
        for v in value if isinstance(value, (tuple, list)) else (value,):
            flag = "--" + name.replace("_", "-")
            if not math.isfinite(v):
                raise ValueError(f"{flag} must be finite, got {v!r}")
            if (v < low) if inclusive else (v <= low):
                raise ValueError(f"{flag} must be {'>=' if inclusive else '>'} {low}, got {v!r}")
            if high is not None and v > high:
                raise ValueError(f"{flag} must be <= {high}, got {v!r}")


def parse_args(cls, argv: list[str] | None, prog: str, description: str | None = None):
    """Parse ``argv`` into an instance of dataclass ``cls``.

    argparse exits 2 on bad flags; values out of range (:data:`FLAG_RANGES`) or an invalid
    environment configuration exit 2 as well, with the usage line, before anything is written.
    """
    parser = build_parser(cls, prog, description)
    ns = parser.parse_args(argv)
    values = vars(ns)
    for f in dataclasses.fields(cls):
        if isinstance(f.default, tuple) and isinstance(values[f.name], list):
            values[f.name] = tuple(values[f.name])
    args = cls(**values)
    try:
        check_ranges(args)
        train_config(args)
        eval_config(args)
    except ValueError as e:
        parser.error(str(e))
    return args


def features_kwargs(args) -> dict:
    """policy_kwargs selecting the network input (``args.features``)."""
    if args.features == "flat":
        return {}
    if args.features == "magnified":
        from train.features import MagnifiedObs

        return {"features_extractor_class": MagnifiedObs}
    raise ValueError(f"features must be 'magnified' or 'flat', got {args.features!r}")


# ---------------------------------------------------------------------- seeds and determinism
def eval_seeds(n: int) -> list[int]:
    """The fixed evaluation seeds ``1_000_000 + j``, never used for training."""
    return [EVAL_SEED_BASE + j for j in range(n)]


def train_env_seed(seed: int, i: int = 0) -> int:
    """The seed of training env ``i`` of a run of seed ``seed`` (disjoint from eval seeds)."""
    if not 0 <= i < 1000:
        raise ValueError(f"at most 1000 training envs, got index {i}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return TRAIN_SEED_BASE + 1000 * int(seed) + int(i)


def seed_everything(seed: int, torch_deterministic: bool = True) -> None:
    """One thread, deterministic torch kernels, and Python/NumPy/torch seeded with ``seed``."""
    import torch
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(bool(torch_deterministic))
    set_random_seed(int(seed))


# ---------------------------------------------------------------------- training envs
class MixedSourceChooser:
    """Each episode's source: the config's own with probability ``paper_fraction``, else
    ``"random"`` (drawn by the env's core from the reset seed). Its own generator is seeded
    from the reset seed, so a seeded training env replays the same choices."""

    def __init__(self, paper_fraction: float):
        if not 0.0 <= paper_fraction <= 1.0:
            raise ValueError(f"paper_fraction must be in [0, 1], got {paper_fraction!r}")
        self.paper_fraction = float(paper_fraction)
        self.rng: np.random.Generator | None = None

    def options(self, seed: int | None, options: dict | None) -> dict:
        if seed is not None or self.rng is None:
            self.rng = np.random.default_rng(None if seed is None else [int(seed), 0x50])
        opts = dict(options or {})
        if "source_position" not in opts and self.rng.uniform() >= self.paper_fraction:
            opts["source_position"] = "random"
        return opts


class RandomSourceEnv(gym.Wrapper):
    """``SLASS-v0`` whose source is drawn anew at most resets, through the reset option
    ``source_position="random"`` (the paper's own source with probability ``paper_fraction``).

    The paper's source is fixed at (100, 100); a policy trained only there can learn the
    heading (1, 1) and ignore the belief. Training on random sources makes it use the
    observation (the source estimate); spaces and observation semantics are unchanged.
    """

    def __init__(self, config: SLASSConfig, paper_fraction: float = 0.25, render_mode: str | None = None):
        super().__init__(SLASSEnv(render_mode=render_mode, config=config))
        self.chooser = MixedSourceChooser(paper_fraction)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.env.reset(seed=seed, options=self.chooser.options(seed, options))


def random_source_parallel_env(config: SLASSConfig, paper_fraction: float = 0.25, reward_sharing: str = "team"):
    """The PettingZoo parallel env with the source drawn anew at most resets (as :class:`RandomSourceEnv`)."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class RandomSourceParallelEnv(BaseParallelWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.chooser = MixedSourceChooser(paper_fraction)

        def reset(self, seed: int | None = None, options: dict | None = None):
            return self.env.reset(seed=seed, options=self.chooser.options(seed, options))

    return RandomSourceParallelEnv(SLASSParallelEnv(config=config, reward_sharing=reward_sharing))


def train_config(args) -> SLASSConfig:
    """The training episodes' :class:`SLASSConfig` from a script's args."""
    return SLASSConfig(
        num_robots=args.num_robots,
        num_robot_particles=args.num_robot_particles,
        num_source_particles=args.num_source_particles,
        max_cycles=args.max_cycles,
        reward_progress=args.reward_progress,
        reward_success=args.reward_success,
        reward_separation=args.reward_separation,
        reward_time=args.reward_time,
        source_min_distance=args.source_min_distance,
    )


def eval_config(args) -> SLASSConfig:
    """The evaluation episodes' config: the paper's (particle counts overridable)."""
    over = {}
    if args.eval_num_robot_particles is not None:
        over["num_robot_particles"] = args.eval_num_robot_particles
    if args.eval_num_source_particles is not None:
        over["num_source_particles"] = args.eval_num_source_particles
    if args.num_robots in (1, 2, 3):
        return SLASSConfig.paper(args.num_robots, **over)
    return SLASSConfig(num_robots=args.num_robots, **over)


def make_gym_env(args, config: SLASSConfig) -> gym.Env:
    """A centralised training env (random sources when ``args.randomize_source``)."""
    if args.randomize_source:
        return RandomSourceEnv(config, args.paper_source_fraction)
    return SLASSEnv(config=config)


def make_parallel_env(args, config: SLASSConfig) -> SLASSParallelEnv:
    """A PettingZoo training env (random sources when ``args.randomize_source``)."""
    sharing = getattr(args, "reward_sharing", "team")
    if args.randomize_source:
        return random_source_parallel_env(config, args.paper_source_fraction, sharing)
    return SLASSParallelEnv(config=config, reward_sharing=sharing)


# ---------------------------------------------------------------------- callbacks
def _base_callback():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class TqdmCallback(_base_callback()):
    """A tqdm progress bar over timesteps, with the recent mean episode return and success."""

    def __init__(self, disable: bool = False, desc: str = "train"):
        super().__init__()
        self.disable = disable
        self.desc = desc
        self.bar = None
        self._last_postfix = 0

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        total = self.locals.get("total_timesteps", 0) - self.model.num_timesteps
        self.bar = tqdm(
            total=total, desc=self.desc, unit="step", disable=self.disable, mininterval=1.0, dynamic_ncols=True
        )

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        if self.num_timesteps - self._last_postfix >= 2000 and len(self.model.ep_info_buffer):
            self._last_postfix = self.num_timesteps
            self.bar.set_postfix(
                ep_return=f"{np.mean([e['r'] for e in self.model.ep_info_buffer]):.1f}",
                ep_len=f"{np.mean([e['l'] for e in self.model.ep_info_buffer]):.0f}",
                refresh=False,
            )
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


@dataclass
class EvalSet:
    """Episodes of one evaluation: a name, a config, seeds, and the env (None: the plain env)."""

    name: str
    config: SLASSConfig
    seeds: list
    env_factory: Callable[[SLASSConfig], gym.Env] | None = None


def evaluate(model, route: str, eval_sets: list[EvalSet]) -> dict:
    """Run the deterministic policy of ``model`` on every set; metrics per set and a score."""
    from policies.rollout import run_episode
    from policies.sb3_policy import SB3Policy

    out: dict = {}
    successes = []
    for s in eval_sets:
        policy = SB3Policy(model=model, route=route, deterministic=True)
        recs = [
            run_episode(s.config, policy, seed, env=None if s.env_factory is None else s.env_factory(s.config))
            for seed in s.seeds
        ]
        succ = [r.success for r in recs]
        successes += succ
        out[s.name] = {
            "episodes": len(recs),
            "success_rate": float(np.mean(succ)),
            "mean_cycles": float(np.mean([r.cycles for r in recs])),
            "mean_cycles_success": float(np.mean([r.cycles for r in recs if r.success])) if any(succ) else None,
            "final_source_error_m": float(np.mean([r.source_error[-1] for r in recs])),
            "mean_return": float(np.mean([np.sum(r.rewards) for r in recs])),
            "separation_violation_cycles": float(
                np.mean([np.sum(np.asarray(r.min_separation[1:]) < s.config.d_min) for r in recs])
            ),
        }
    cycles = np.mean([v["mean_cycles"] for v in out.values()]) if out else 0.0
    # higher is better: success first, then fewer cycles
    out["score"] = float(np.mean(successes) - 1e-4 * cycles) if successes else 0.0
    return out


class SeededEvalCallback(_base_callback()):
    """Every ``eval_freq`` timesteps: the deterministic policy on fixed seeds; TensorBoard
    scalars ``eval_<set>/...``; the best model (success, then fewer cycles) saved."""

    def __init__(self, route: str, eval_sets: list[EvalSet], eval_freq: int, best_path: Path | None, verbose: int = 0):
        super().__init__(verbose)
        self.route = route
        self.eval_sets = eval_sets
        self.eval_freq = int(eval_freq)
        self.best_path = best_path
        self.best_score = -np.inf
        self.best_timestep = None
        self.history: list[dict] = []
        self._next = self.eval_freq

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.run_eval()
        return True

    def run_eval(self) -> dict:
        t0 = time.perf_counter()
        res = evaluate(self.model, self.route, self.eval_sets)
        res["timestep"] = int(self.num_timesteps)
        res["eval_seconds"] = round(time.perf_counter() - t0, 2)
        self.history.append(res)
        for name, metrics in res.items():
            if isinstance(metrics, dict):
                for key, v in metrics.items():
                    if v is not None:
                        self.logger.record(f"eval_{name}/{key}", v)
        self.logger.record("eval/score", res["score"])
        self.logger.dump(self.num_timesteps)
        if res["score"] > self.best_score:
            self.best_score = res["score"]
            self.best_timestep = int(self.num_timesteps)
            if self.best_path is not None:
                self.model.save(str(self.best_path))
        if self.verbose:
            print(f"[eval @ {self.num_timesteps}] " + json.dumps({k: v for k, v in res.items()}), file=sys.stderr)
        return res


# ---------------------------------------------------------------------- run record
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
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("numpy", "torch", "stable_baselines3", "gymnasium", "pettingzoo", "supersuit", "scipy"):
        try:
            out[pkg] = md.version(pkg.replace("_", "-"))
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def common_eval_sets(args) -> list[EvalSet]:
    """The paper's config on the fixed eval seeds, plus random sources if training used them."""
    cfg = eval_config(args)
    sets = [EvalSet("paper", cfg, eval_seeds(args.n_eval_episodes))]
    if args.randomize_source and args.n_eval_random_source > 0:
        seeds = [EVAL_SEED_BASE + 500_000 + j for j in range(args.n_eval_random_source)]
        sets.append(
            EvalSet(
                "random_source",
                cfg,
                seeds,
                lambda c: SLASSEnv(
                    config=c.replace(source_position="random", source_min_distance=args.source_min_distance)
                ),
            )
        )
    return sets


def run_training(
    args, *, algo: str, route: str, make_venv: Callable, make_model: Callable, command: str, argv: list[str] | None
) -> dict:
    """Seed, build env and model, learn with the callbacks, save the run and its metadata.

    Returns ``{"model", "run_dir", "model_path", "metadata"}``.
    """
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    seed_everything(args.seed, args.torch_deterministic)
    run_name = args.run_name or f"{algo.lower()}_{route}_K{args.num_robots}_s{args.seed}"
    config = train_config(args)  # invalid values raise ValueError here, before anything is written
    eval_config(args)
    run_dir = Path(args.out) / run_name
    run_dir.mkdir(parents=True, exist_ok=True)
    venv = make_venv(args, config)
    model = make_model(args, venv)

    n_envs = venv.num_envs
    callbacks = [TqdmCallback(disable=not args.progress, desc=run_name)]
    if args.checkpoint_freq > 0:
        callbacks.append(
            CheckpointCallback(
                save_freq=max(args.checkpoint_freq // n_envs, 1),
                save_path=str(run_dir / "checkpoints"),
                name_prefix=algo.lower(),
            )
        )
    eval_cb = None
    if args.eval_freq > 0 and args.n_eval_episodes > 0:
        eval_cb = SeededEvalCallback(route, common_eval_sets(args), args.eval_freq, run_dir / "best_model.zip")
        callbacks.append(eval_cb)

    t0 = time.perf_counter()
    model.learn(
        total_timesteps=args.total_timesteps, callback=CallbackList(callbacks), tb_log_name=run_name, progress_bar=False
    )
    train_seconds = time.perf_counter() - t0
    final_path = run_dir / "final_model.zip"
    model.save(str(final_path))
    final_eval = None
    if eval_cb is not None:
        final_eval = eval_cb.run_eval()  # also updates best_model.zip if the final model is best
    total_seconds = time.perf_counter() - t0
    venv.close()

    chosen = final_path
    if args.ship_model == "best" and eval_cb is not None and (run_dir / "best_model.zip").is_file():
        chosen = run_dir / "best_model.zip"
    metadata = {
        "name": args.ship_as or run_name,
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
        "train_env_seeds": [train_env_seed(args.seed, i) for i in range(min(getattr(args, "n_envs", 1), 1000))],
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
            "reward_sharing": getattr(args, "reward_sharing", "team"),
        },
        "eval_config": eval_config(args).to_dict(),
        "eval_history": eval_cb.history if eval_cb else [],
        "final_eval": final_eval,
        "best_timestep": eval_cb.best_timestep if eval_cb else None,
        "shipped_checkpoint": "best" if chosen.name == "best_model.zip" else "final",
        "observation_shape": list(model.observation_space.shape),
        "action_shape": list(model.action_space.shape),
    }
    (run_dir / "metadata.json").write_text(json.dumps(metadata, indent=2))
    model_path = chosen
    if args.ship_as:
        MODELS_DIR.mkdir(parents=True, exist_ok=True)
        model_path = MODELS_DIR / f"{args.ship_as}.zip"
        shutil.copyfile(chosen, model_path)
        (MODELS_DIR / f"{args.ship_as}.json").write_text(json.dumps(metadata, indent=2) + "\n")
    print(f"{run_name}: {model.num_timesteps} timesteps in {total_seconds:.0f} s; model {model_path}", file=sys.stderr)
    return {"model": model, "run_dir": run_dir, "model_path": model_path, "metadata": metadata}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def command_line(prog: str, argv: list[str] | None) -> str:
    """The exact command of a run, for the metadata."""
    import shlex

    argv = sys.argv[1:] if argv is None else argv
    return " ".join([prog] + [shlex.quote(a) for a in argv])
