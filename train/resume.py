"""Checkpoints that a killed training run resumes from (``slass train ... --resume``).

Every ``checkpoint_freq`` timesteps :class:`ResumableCheckpoint` writes, into
``run_dir/checkpoints/``, the SB3 model (``<algo>_<steps>_steps.zip``: weights and
optimiser state), for an off-policy algorithm its replay buffer, and ``state.json``: the
timesteps reached, the training wall time so far and the evaluation history (with the
best score and its timestep). Each file is written under a temporary name and renamed,
the replay buffer to a new file per checkpoint, and ``state.json`` last, atomically: it
always names a complete checkpoint whose files are all its own, whatever instant a kill
comes (the older buffers are deleted only after the switch).

:func:`restore` loads the checkpoint that ``state.json`` names into a freshly built model
and returns the saved state; :func:`train.run.run_training` then learns the remaining
``total_timesteps - timesteps`` without resetting the step counter (so schedules and
TensorBoard continue where they stopped). A resumed run continues the same weights,
optimiser and replay buffer, but not the envs' mid-episode state and random streams: its
weights are not bit-identical to an uninterrupted run's, and its metadata says
``resumed_from``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.save_util import load_from_zip_file, recursive_setattr

from train.record import read_json_object, save_atomically, write_json

STATE = "state.json"


class ResumableCheckpoint(BaseCallback):
    """Every ``save_freq`` calls (one per vec-env step): model, replay buffer, ``state.json``.

    ``eval_cb`` (a :class:`train.evaluation.SeededEvalCallback` or None) provides the
    evaluation history; ``seconds_before`` is the wall time of earlier segments of a
    resumed run.
    """

    def __init__(self, save_freq: int, path: Path, prefix: str, eval_cb: Any = None, seconds_before: float = 0.0):
        super().__init__()
        self.save_freq = max(int(save_freq), 1)
        self.path = Path(path)
        self.prefix = prefix
        self.eval_cb = eval_cb
        self.seconds_before = float(seconds_before)
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save()
        return True

    def save(self) -> Path:
        """Write a complete checkpoint now; returns the model zip."""
        self.path.mkdir(parents=True, exist_ok=True)
        steps = int(self.model.num_timesteps)
        model_path = self.path / f"{self.prefix}_{steps}_steps.zip"
        save_atomically(self.model.save, model_path)
        buffer = None
        if getattr(self.model, "replay_buffer", None) is not None:
            # a new file per checkpoint, never the one state.json names: a kill mid-write leaves
            # the previous checkpoint whole; the older buffers go once state.json names this one
            buffer = self.path / f"{self.prefix}_{steps}_steps_replay_buffer.pkl"
            save_atomically(self.model.save_replay_buffer, buffer)  # type: ignore[attr-defined]  # off-policy only
        best = None
        if self.eval_cb is not None and self.eval_cb.best_state is not None:
            # the best weights as of this checkpoint, beside the best score it records
            import torch

            best = self.path / f"{self.prefix}_{steps}_steps_best.pt"
            save_atomically(lambda p: torch.save(self.eval_cb.best_state, p), best)
        state = {
            "timesteps": steps,
            "model": model_path.name,
            "replay_buffer": buffer.name if buffer else None,
            "best_weights": best.name if best else None,
            "train_seconds": self.seconds_before + time.perf_counter() - self._t0,
            "eval": self.eval_cb.state() if self.eval_cb is not None else None,
        }
        write_json(self.path / STATE, state, indent=1)  # atomic: the switch to the new checkpoint
        keep = {p for p in (model_path, buffer, best) if p is not None}
        for pattern in (f"{self.prefix}_*replay_buffer.pkl", f"{self.prefix}_*_best.pt", f".{self.prefix}_*.tmp.*"):
            for old in self.path.glob(pattern):  # older buffers and best weights, and a killed write's leftovers
                if old not in keep:
                    old.unlink(missing_ok=True)
        return model_path


def read_state(state_path: Path) -> dict:
    """``state.json`` checked field by field: ``ValueError`` naming the file and what is wrong."""
    state = read_json_object(state_path, "--resume: the checkpoint state")
    problems = []
    if not isinstance(state.get("model"), str) or not state["model"] or "/" in state["model"]:
        problems.append("'model' (the checkpoint's file name)")
    steps = state.get("timesteps")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        problems.append("'timesteps' (an integer >= 0)")
    for name in ("replay_buffer", "best_weights"):
        value = state.get(name)
        if value is not None and (not isinstance(value, str) or not value or "/" in value):
            problems.append(f"'{name}' (a file name or null)")
    seconds = state.get("train_seconds")
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not seconds >= 0:
        problems.append("'train_seconds' (a number >= 0)")
    ev = state.get("eval")
    if ev is not None and not (
        isinstance(ev, dict)
        and isinstance(ev.get("history"), list)
        and isinstance(ev.get("best_score"), (int, float))
        and not isinstance(ev.get("best_score"), bool)
        and (ev.get("best_timestep") is None or isinstance(ev.get("best_timestep"), int))
    ):
        problems.append("'eval' (null, or history, best_score and best_timestep)")
    if problems:
        raise ValueError(f"--resume: {state_path} lacks or has a bad {', '.join(problems)}")
    return state


def restore(model: Any, checkpoints: Path) -> dict | None:
    """Load the checkpoint named by ``checkpoints/state.json`` into ``model``; None if there is none.

    Raises:
        ValueError: the state names a file that is missing or does not fit the model
            (another algorithm, network or K).
    """
    state_path = Path(checkpoints) / STATE
    if not state_path.exists():
        return None
    state = read_state(state_path)
    model_path = state_path.parent / state["model"]
    if not model_path.exists():
        raise ValueError(f"--resume: {state_path} names {model_path.name}, which is missing")
    try:
        _, params, variables = load_from_zip_file(str(model_path), device=model.device)
        model.set_parameters(params, exact_match=True, device=model.device)  # weights and optimisers
    except Exception as e:  # noqa: BLE001 - any mismatch is the user's wrong run directory
        raise ValueError(f"--resume: {model_path} does not fit this run's model ({e})") from None
    for name, value in (variables or {}).items():  # e.g. SAC's log_ent_coef
        if value is not None:
            recursive_setattr(model, f"{name}.data", value.data)
    if state.get("replay_buffer"):
        buffer = state_path.parent / state["replay_buffer"]
        try:
            model.load_replay_buffer(str(buffer))
        except Exception as e:  # noqa: BLE001 - a missing or damaged buffer: name the file
            raise ValueError(
                f"--resume: {state_path} names the replay buffer {buffer.name}: unreadable ({e})"
            ) from None
    model.num_timesteps = int(state["timesteps"])
    return state
