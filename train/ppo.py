"""PPO's knobs and model, shared by the centralised (:mod:`train.ppo_central`) and the
shared-network (:mod:`train.ppo_shared`) scripts."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from train.args import NetArgs, features_kwargs
from train.flags import arg
from train.run import tensorboard_dir

ACTIVATIONS = ("tanh", "relu")


@dataclass
class PPOArgs(NetArgs):
    """PPO."""

    learning_rate: float = arg(3e-4, "Adam learning rate")
    n_steps: int = arg(256, "rollout length per env between updates (times num_envs steps an update)")
    batch_size: int = arg(256, "minibatch size (16 minibatches an epoch at the default num_envs x n_steps)")
    n_epochs: int = arg(10, "epochs per update")
    gamma: float = arg(0.99, "discount factor")
    gae_lambda: float = arg(0.95, "GAE lambda")
    clip_range: float = arg(0.2, "PPO clip range")
    ent_coef: float = arg(0.0, "entropy bonus coefficient")
    vf_coef: float = arg(0.5, "value loss coefficient")
    max_grad_norm: float = arg(0.5, "gradient norm clip")
    normalize_reward: bool = arg(True, "divide rewards by a running std of the return (VecNormalize; training only)")
    log_std_init: float = arg(-0.5, "initial log std of the Gaussian policy")
    activation: str = arg("tanh", "hidden activation", ACTIVATIONS)


def monitor_and_normalize(args: PPOArgs, venv: Any) -> Any:
    """``VecMonitor`` (episode returns in the logs stay the env's own), then, with
    ``normalize_reward``, ``VecNormalize`` of the rewards only (observations are already
    normalised by the env: nothing to save with the model)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecMonitor(venv)
    if args.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)
    return venv


def activation_class(name: str) -> Any:
    """The torch module class of a hidden activation named in :data:`ACTIVATIONS`."""
    from torch import nn

    if name not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {ACTIVATIONS}, got {name!r}")
    return {"tanh": nn.Tanh, "relu": nn.ReLU}[name]


def make_ppo(args: PPOArgs, venv: Any, seed: int | None) -> Any:
    """``PPO("MlpPolicy", venv, ...)`` with every knob of ``args``, on the CPU."""
    from stable_baselines3 import PPO

    act = activation_class(args.activation)
    return PPO(
        "MlpPolicy",
        venv,
        learning_rate=args.learning_rate,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        vf_coef=args.vf_coef,
        max_grad_norm=args.max_grad_norm,
        policy_kwargs=dict(
            **features_kwargs(args), net_arch=list(args.net_arch), activation_fn=act, log_std_init=args.log_std_init
        ),
        tensorboard_log=tensorboard_dir(args),
        seed=seed,
        device="cpu",
        verbose=0,
    )
