"""PPO, centralised: one policy network drives all K robots of ``SLASS-v0``.

    slass train ppo --num-robots 2 --total-timesteps 200000 --ship-as ppo_K2
    python -m train.ppo_central --help

CleanRL style: the config dataclass below lists every knob with one line of doc (each is
a ``--flag``); the script then builds the env, the model and the callbacks and learns.
"""

from __future__ import annotations

from dataclasses import dataclass

from train.common import arg, command_line, features_kwargs, make_gym_env, parse_args, run_training, train_env_seed


@dataclass
class Args:
    # --- run
    seed: int = arg(0, "run seed: torch/NumPy/Python, and the training env seeds 2_000_000 + 1000 seed + i")
    total_timesteps: int = arg(200_000, "env steps (control cycles) to train for")
    out: str = arg("runs", "directory of the runs (TensorBoard logs, checkpoints, models, metadata)")
    run_name: str | None = arg(None, "sub-directory of the run; default ppo_central_K<K>_s<seed>")
    ship_as: str | None = arg(None, "also copy the model and metadata to policies/models/<name>.zip/.json")
    ship_model: str = arg("best", "which model to ship: 'best' (eval score) or 'final'", ("best", "final"))
    progress: bool = arg(True, "show a tqdm progress bar")
    torch_deterministic: bool = arg(True, "torch.use_deterministic_algorithms (same seed -> same weights)")
    checkpoint_freq: int = arg(50_000, "save a checkpoint every this many timesteps (0: never)")
    # --- environment (training episodes)
    num_robots: int = arg(2, "K, number of robots")
    num_robot_particles: int | None = arg(None, "M_r of the training filter (None: the paper's preset for K)")
    num_source_particles: int | None = arg(None, "M_s of the training filter (None: the paper's preset for K)")
    max_cycles: int = arg(500, "episode length limit (cycles)")
    reward_progress: float = arg(1.0, "reward per metre of mean progress toward the source")
    reward_success: float = arg(10.0, "bonus when every robot has stopped at the source")
    reward_separation: float = arg(0.0, "penalty per robot pair closer than d_min, per cycle")
    reward_time: float = arg(0.0, "penalty per cycle")
    randomize_source: bool = arg(True, "draw the source anew each training episode (else always the paper's)")
    paper_source_fraction: float = arg(0.25, "with randomize_source: share of episodes with the paper's source")
    source_min_distance: float = arg(20.0, "with randomize_source: minimum distance source - robot starts (m)")
    # --- evaluation (the paper's config, fixed seeds 1_000_000 + j)
    eval_freq: int = arg(25_000, "evaluate every this many timesteps (0: never)")
    n_eval_episodes: int = arg(10, "evaluation episodes on the paper's source")
    n_eval_random_source: int = arg(10, "evaluation episodes on random sources (with randomize_source)")
    eval_num_robot_particles: int | None = arg(None, "M_r of the evaluation filter (None: the paper's)")
    eval_num_source_particles: int | None = arg(None, "M_s of the evaluation filter (None: the paper's)")
    # --- PPO
    n_envs: int = arg(1, "training envs (DummyVecEnv, one process)")
    learning_rate: float = arg(3e-4, "Adam learning rate")
    n_steps: int = arg(2048, "rollout length per env between updates")
    batch_size: int = arg(64, "minibatch size")
    n_epochs: int = arg(10, "epochs per update")
    gamma: float = arg(0.99, "discount factor")
    gae_lambda: float = arg(0.95, "GAE lambda")
    clip_range: float = arg(0.2, "PPO clip range")
    ent_coef: float = arg(0.0, "entropy bonus coefficient")
    vf_coef: float = arg(0.5, "value loss coefficient")
    max_grad_norm: float = arg(0.5, "gradient norm clip")
    normalize_reward: bool = arg(True, "divide rewards by a running std of the return (VecNormalize; training only)")
    log_std_init: float = arg(-0.5, "initial log std of the Gaussian policy")
    features: str = arg(
        "flat", "network input: 'flat' (the observation) or 'magnified' (plus its soft sign)", ("flat", "magnified")
    )
    net_arch: tuple[int, ...] = arg((64, 64), "hidden layer sizes of the policy and value MLPs")
    activation: str = arg("tanh", "hidden activation", ("tanh", "relu"))


def make_venv(args: Args, config):
    """DummyVecEnv of ``n_envs`` centralised envs, seeded train_env_seed(seed, i), with VecMonitor."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    venv = DummyVecEnv([lambda: make_gym_env(args, config) for _ in range(args.n_envs)])
    venv.seed(train_env_seed(args.seed, 0))  # env i gets train_env_seed(seed, 0) + i at the first reset
    venv = VecMonitor(venv)  # episode returns in the logs stay the env's own
    if args.normalize_reward:  # observations are already normalised by the env: rewards only, nothing to save
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)
    return venv


def make_model(args: Args, venv):
    from stable_baselines3 import PPO
    from torch import nn

    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[args.activation]
    model = PPO(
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
        tensorboard_log=str(_tb_dir(args)),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    venv.seed(train_env_seed(args.seed, 0))  # PPO(seed=) re-seeded the envs with `seed`; use the disjoint ones
    return model


def _tb_dir(args):
    from pathlib import Path

    return Path(args.out) / "tensorboard"


def train(args: Args, argv: list[str] | None = None) -> dict:
    if args.activation not in ("tanh", "relu"):
        raise ValueError(f"activation must be tanh or relu, got {args.activation!r}")
    return run_training(
        args,
        algo="PPO",
        route="central",
        make_venv=make_venv,
        make_model=make_model,
        command=command_line("slass train ppo", argv),
        argv=argv,
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv, prog="slass train ppo", description=__doc__)
    train(args, argv)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
