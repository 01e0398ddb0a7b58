"""One training run, start to end: seed everything, build the env and the model (the
script's ``make_venv`` / ``make_model``), learn with the callbacks (progress, checkpoints,
seeded evaluation), save the models (SB3 ``.zip`` checkpoints to resume from, and the
agents in the safe ``.pt`` + ``.json`` format) and write the run record (:mod:`train.record`).

A run of seed ``s`` seeds Python, NumPy and torch with ``s``
(``stable_baselines3.common.utils.set_random_seed``) on one thread with deterministic torch
kernels; its envs and evaluations are seeded as :mod:`train.envs` and
:mod:`train.evaluation` describe.
"""

from __future__ import annotations

import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from train.envs import check_configs, train_config
from train.flags import check_choices, check_paths, check_ranges


def seed_everything(seed: int, torch_deterministic: bool = True) -> None:
    """One thread, deterministic torch kernels, and Python/NumPy/torch seeded with ``seed``."""
    import torch
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(bool(torch_deterministic))
    set_random_seed(int(seed))


def command_line(prog: str, argv: list[str] | None) -> str:
    """The exact command of a run, for the metadata."""
    argv = sys.argv[1:] if argv is None else argv
    return " ".join([prog] + [shlex.quote(a) for a in argv])


def tensorboard_dir(args: Any) -> str:
    """Where the TensorBoard logs of every run under ``args.out`` go."""
    return str(Path(args.out) / "tensorboard")


def run_training(
    args: Any, *, algo: str, route: str, make_venv: Callable, make_model: Callable, prog: str, argv: list[str] | None
) -> dict:
    """Seed, build env and model, learn with the callbacks, save the run and its metadata.

    ``prog`` is the command (``"slass train ppo"``) recorded with ``argv`` in the metadata.
    Returns ``{"model", "run_dir", "model_path", "metadata"}`` (``model_path``: the shipped
    agent's ``.pt``, e.g. ``run_dir/best_model.pt``).
    """
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from train.evaluation import SeededEvalCallback, TqdmCallback, common_eval_sets
    from train.record import lock_run, run_metadata, write_record
    from train.resume import ResumableCheckpoint, restore

    seed_everything(args.seed, args.torch_deterministic)
    run_name = args.run_name or f"{algo.lower()}_{route}_K{args.num_robots}_s{args.seed}"
    for check in (check_ranges, check_paths, check_choices, check_configs):  # ValueError before any write
        check(args)
    config = train_config(args)
    run_dir = Path(args.out) / run_name
    run_lock = lock_run(run_dir)  # held until this function returns
    venv = make_venv(args, config)
    model = make_model(args, venv)

    resumed = restore(model, run_dir / "checkpoints") if args.resume else None
    done = model.num_timesteps if resumed else 0
    seconds_before = float(resumed["train_seconds"]) if resumed else 0.0

    eval_cb = None
    if args.eval_freq > 0 and args.n_eval_episodes > 0:
        eval_cb = SeededEvalCallback(route, common_eval_sets(args), args.eval_freq, run_dir / "best_model.zip")
        if resumed:
            best = resumed.get("best_weights")
            eval_cb.restore(resumed["eval"], done, run_dir / "checkpoints" / best if best else None)
    callbacks: list[BaseCallback] = [TqdmCallback(disable=not args.progress, desc=run_name)]
    if eval_cb is not None:
        callbacks.append(eval_cb)  # before the checkpoint, so that a checkpoint holds the evaluation of its step
    if args.checkpoint_freq > 0:
        callbacks.append(
            ResumableCheckpoint(
                args.checkpoint_freq // venv.num_envs, run_dir / "checkpoints", algo.lower(), eval_cb, seconds_before
            )
        )

    t0 = time.perf_counter()
    model.learn(  # 0 steps left (a resumed run that had reached its total): only the callbacks' set-up
        total_timesteps=max(args.total_timesteps - done, 0),
        callback=CallbackList(callbacks),
        tb_log_name=run_name,
        reset_num_timesteps=resumed is None,
        progress_bar=False,
    )
    train_seconds = seconds_before + time.perf_counter() - t0
    model.save(str(run_dir / "final_model.zip"))  # SB3 checkpoints (.zip) to resume training; agents: .pt
    if eval_cb is not None:
        eval_cb.run_eval()  # the final evaluation; also updates best_model.zip if the final model is best
    total_seconds = seconds_before + time.perf_counter() - t0
    venv.close()

    best_state = eval_cb.best_state if eval_cb is not None else None
    shipped = "best" if args.ship_model == "best" and best_state is not None else "final"
    metadata = run_metadata(
        args,
        name=args.ship_as or run_name,
        algo=algo,
        route=route,
        model=model,
        config=config,
        eval_cb=eval_cb,
        shipped=shipped,
        command=command_line(prog, argv),
        argv=argv,
        seconds=(total_seconds, train_seconds),
    )
    metadata["resumed_from"] = int(resumed["timesteps"]) if resumed else None
    model_path = write_record(run_dir, model, metadata, best_state, args.ship_as)
    print(f"{run_name}: {model.num_timesteps} timesteps in {total_seconds:.0f} s; model {model_path}", file=sys.stderr)
    run_lock.close()
    return {"model": model, "run_dir": run_dir, "model_path": model_path, "metadata": metadata}
