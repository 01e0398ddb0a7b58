"""Evaluation during training and the training callbacks: seeded evaluation sets, the
deterministic policy's metrics on them, a tqdm progress bar, and the periodic evaluation
that keeps the best model.

Evaluation episodes use the fixed seeds :func:`eval_seeds` ``= 1_000_000 + j`` (random
sources: ``1_500_000 + j``), the same at every evaluation and for every run, never used for
training; reports of shipped models use seeds ``0 .. N-1``, used by neither.
"""

from __future__ import annotations

import json
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from slass_env.envs.gym_env import SLASSEnv
from slass_env.model.config import SLASSConfig
from train.envs import eval_config
from train.record import save_atomically

EVAL_SEED_BASE = 1_000_000
RANDOM_SOURCE_EVAL_SEED_BASE = EVAL_SEED_BASE + 500_000


def eval_seeds(n: int) -> list[int]:
    """The fixed evaluation seeds ``1_000_000 + j``, never used for training."""
    return [EVAL_SEED_BASE + j for j in range(n)]


@dataclass
class EvalSet:
    """Episodes of one evaluation: a name, a config, seeds, and the env (None: the plain env)."""

    name: str
    config: SLASSConfig
    seeds: list
    env_factory: Callable[[SLASSConfig], gym.Env] | None = None


def common_eval_sets(args: Any) -> list[EvalSet]:
    """The paper's config on the fixed eval seeds, plus random sources if training used them."""
    cfg = eval_config(args)
    sets = [EvalSet("paper", cfg, eval_seeds(args.n_eval_episodes))]
    if args.randomize_source and args.n_eval_random_source > 0:
        seeds = [RANDOM_SOURCE_EVAL_SEED_BASE + j for j in range(args.n_eval_random_source)]
        distance = args.source_min_distance
        sets.append(
            EvalSet(
                "random_source",
                cfg,
                seeds,
                lambda c: SLASSEnv(config=c.replace(source_position="random", source_min_distance=distance)),
            )
        )
    return sets


def evaluate(
    model: Any, route: str, eval_sets: list[EvalSet], policy_options: Callable[[int], dict] | None = None
) -> dict:
    """Run the deterministic policy of ``model`` on every set; metrics per set and a score.

    ``policy_options``: the :class:`policies.learned.policy.SB3Policy` options for a set's K (the
    d_min projection, approach slots: the agent as deployed); None runs the raw network."""
    from policies.learned.policy import SB3Policy
    from policies.rollout import run_episode

    out: dict = {}
    successes = []
    for s in eval_sets:
        options = policy_options(s.config.num_robots) if policy_options is not None else {}
        policy = SB3Policy(model=model, route=route, deterministic=True, **options)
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


class TqdmCallback(BaseCallback):
    """A tqdm progress bar over timesteps, with the recent mean episode return and success."""

    def __init__(self, disable: bool = False, desc: str = "train") -> None:
        super().__init__()
        self.disable = disable
        self.desc = desc
        self.bar: Any = None  # a tqdm bar, made when training starts
        self._last_postfix = 0

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        total = self.locals.get("total_timesteps", 0) - self.model.num_timesteps
        self.bar = tqdm(
            total=total, desc=self.desc, unit="step", disable=self.disable, mininterval=1.0, dynamic_ncols=True
        )

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        episodes = cast(deque, self.model.ep_info_buffer)  # SB3 makes it before the first step
        if self.num_timesteps - self._last_postfix >= 2000 and len(episodes):
            self._last_postfix = self.num_timesteps
            self.bar.set_postfix(
                ep_return=f"{np.mean([e['r'] for e in episodes]):.1f}",
                ep_len=f"{np.mean([e['l'] for e in episodes]):.0f}",
                refresh=False,
            )
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class SeededEvalCallback(BaseCallback):
    """Every ``eval_freq`` timesteps: the deterministic policy on fixed seeds; TensorBoard
    scalars ``eval_<set>/...``; the best model (success, then fewer cycles) kept in memory
    (:attr:`best_state`) and saved to ``best_path`` (an SB3 zip)."""

    def __init__(
        self, route: str, eval_sets: list[EvalSet], eval_freq: int, best_path: Path | None, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.route = route
        self.eval_sets = eval_sets
        self.eval_freq = int(eval_freq)
        self.best_path = best_path
        self.best_score = -np.inf
        self.best_timestep: int | None = None
        self.best_state: dict | None = None  # the best policy's weights (saved as a safe agent at the end)
        self.history: list[dict] = []
        self._next = self.eval_freq

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.run_eval()
        return True

    def run_eval(self) -> dict:
        """One evaluation now: metrics logged and appended to :attr:`history`; the best kept."""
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
            self.best_state = {k: v.detach().clone() for k, v in self.model.policy.state_dict().items()}
            if self.best_path is not None:
                save_atomically(self.model.save, Path(self.best_path))  # whole or the previous one
        if self.verbose:
            print(f"[eval @ {self.num_timesteps}] " + json.dumps(res), file=sys.stderr)
        return res

    def state(self) -> dict:
        """What a resumed run needs (:mod:`train.resume`): history, best score and timestep."""
        return {"history": self.history, "best_score": self.best_score, "best_timestep": self.best_timestep}

    def restore(self, state: dict | None, timesteps: int, best_weights: Path | None = None) -> None:
        """Continue from a checkpoint's :meth:`state` at ``timesteps``; the best weights are the
        checkpoint's own ``best_weights`` (the ones of its best score), or for a checkpoint
        written before 0.3, read back from ``best_path``."""
        import torch
        from stable_baselines3.common.save_util import load_from_zip_file

        if state:
            self.history = list(state["history"])
            self.best_score = float(state["best_score"])
            self.best_timestep = state["best_timestep"]
            if self.best_timestep is None:
                return
            try:
                if best_weights is not None:
                    self.best_state = torch.load(best_weights, map_location="cpu", weights_only=True)
                elif self.best_path is not None and Path(self.best_path).exists():
                    # SB3 types the params as tensors: "policy" is the policy's state dict
                    self.best_state = load_from_zip_file(str(self.best_path), device="cpu")[1]["policy"]  # type: ignore[assignment]
            except Exception as e:  # noqa: BLE001 - a missing or damaged file: name it
                raise ValueError(
                    f"--resume: the best weights {best_weights or self.best_path} are unreadable ({e})"
                ) from None
        self._next = (int(timesteps) // self.eval_freq + 1) * self.eval_freq if self.eval_freq > 0 else 0
