"""PPO, centralised: one policy network drives all K robots of ``SLASS-v0``.

    slass train ppo --num-robots 2 --total-timesteps 200000 --ship-as ppo_K2
    python -m train.ppo_central --help

CleanRL style: the config dataclass below lists this script's knobs with one line of doc
(each is a ``--flag``) on top of the shared run / environment / evaluation sections
(:mod:`train.args`) and PPO's (:mod:`train.ppo`); the script then builds the env and the
model, and :func:`train.run.run_training` learns, evaluates and records the run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from slass_env.model.config import SLASSConfig
from train.args import EnvArgs, EvalArgs, RunArgs
from train.envs import check_configs, train_env_seed
from train.flags import arg, parse_args
from train.ppo import PPOArgs, make_ppo, monitor_and_normalize
from train.run import run_training
from train.sb3_vec_env import central_venv

PROG = "slass train ppo"


@dataclass
class Args(RunArgs, EnvArgs, EvalArgs, PPOArgs):
    """PPO, centralised."""

    total_timesteps: int = arg(200_000, "env steps (control cycles) to train for")


def make_venv(args: Args, config: SLASSConfig) -> Any:
    """``num_envs`` centralised envs (batched, or SB3's DummyVecEnv), seeded train_env_seed(seed, i), monitored."""
    venv = central_venv(args, config)
    venv.seed(train_env_seed(args.seed, 0))  # env i gets train_env_seed(seed, 0) + i at the first reset
    return monitor_and_normalize(args, venv)


def make_model(args: Args, venv: Any) -> Any:
    model = make_ppo(args, venv, seed=args.seed)
    venv.seed(train_env_seed(args.seed, 0))  # PPO(seed=) re-seeded the envs with `seed`; use the disjoint ones
    return model


def train(args: Args, argv: list[str] | None = None) -> dict:
    return run_training(
        args, algo="PPO", route="central", make_venv=make_venv, make_model=make_model, prog=PROG, argv=argv
    )


def parse(argv: list[str] | None = None) -> Args:
    """The run's config from its flags; exit 2 with the usage line on bad ones."""
    return parse_args(Args, argv, prog=PROG, description=__doc__, check=check_configs)


def main(argv: list[str] | None = None) -> int:
    train(parse(argv), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
