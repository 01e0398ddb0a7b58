"""SAC, centralised: one off-policy actor-critic drives all K robots of ``SLASS-v0``.

    slass train sac --num-robots 2 --total-timesteps 60000
    python -m train.sac_central --help

CleanRL style: the config dataclass below lists this script's knobs with one line of doc
(each is a ``--flag``) on top of the shared run / environment / evaluation / network
sections (:mod:`train.args`); the script then builds the env and the model, and
:func:`train.run.run_training` learns, evaluates and records the run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from slass_env.model.config import SLASSConfig
from train.args import EnvArgs, EvalArgs, NetArgs, RunArgs, features_kwargs
from train.envs import check_configs, train_env_seed
from train.flags import arg, parse_args
from train.run import run_training, tensorboard_dir
from train.sb3_vec_env import central_venv

PROG = "slass train sac"


@dataclass
class Args(RunArgs, EnvArgs, EvalArgs, NetArgs):
    """SAC."""

    total_timesteps: int = arg(60_000, "env steps (control cycles) to train for")
    num_envs: int = arg(4, "training envs, advanced together (one process); SAC takes one gradient step per batch")
    learning_rate: float = arg(3e-4, "Adam learning rate (actor, critics, entropy coefficient)")
    buffer_size: int = arg(100_000, "replay buffer size (transitions)")
    learning_starts: int = arg(2_000, "uniform random actions for this many steps before learning")
    batch_size: int = arg(256, "minibatch size")
    tau: float = arg(0.005, "target network soft-update rate")
    gamma: float = arg(0.99, "discount factor")
    train_freq: int = arg(1, "env steps between gradient phases")
    gradient_steps: int = arg(1, "gradient steps per phase")
    ent_coef: str = arg("auto", "entropy coefficient: 'auto' (learned, SAC v2) or a number")


def make_venv(args: Args, config: SLASSConfig) -> Any:
    """``num_envs`` centralised envs (batched, or SB3's DummyVecEnv), with VecMonitor."""
    from stable_baselines3.common.vec_env import VecMonitor

    return VecMonitor(central_venv(args, config))


def make_model(args: Args, venv: Any) -> Any:
    from stable_baselines3 import SAC

    ent = args.ent_coef if args.ent_coef.startswith("auto") else float(args.ent_coef)
    model = SAC(
        "MlpPolicy",
        venv,
        learning_rate=args.learning_rate,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        tau=args.tau,
        gamma=args.gamma,
        train_freq=args.train_freq,
        gradient_steps=args.gradient_steps,
        ent_coef=ent,
        policy_kwargs=dict(**features_kwargs(args), net_arch=list(args.net_arch)),
        tensorboard_log=tensorboard_dir(args),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    venv.seed(train_env_seed(args.seed, 0))  # SAC(seed=) seeded the envs with `seed`; use the disjoint ones
    return model


def train(args: Args, argv: list[str] | None = None) -> dict:
    return run_training(
        args, algo="SAC", route="central", make_venv=make_venv, make_model=make_model, prog=PROG, argv=argv
    )


def parse(argv: list[str] | None = None) -> Args:
    """The run's config from its flags; exit 2 with the usage line on bad ones."""
    return parse_args(Args, argv, prog=PROG, description=__doc__, check=check_configs)


def main(argv: list[str] | None = None) -> int:
    train(parse(argv), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
