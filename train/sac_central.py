"""SAC, centralised: one off-policy actor-critic drives all K robots of ``SLASS-v0``.

    slass train sac --num-robots 2 --total-timesteps 60000
    python -m train.sac_central --help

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
    total_timesteps: int = arg(60_000, "env steps (control cycles) to train for")
    out: str = arg("runs", "directory of the runs (TensorBoard logs, checkpoints, models, metadata)")
    run_name: str | None = arg(None, "sub-directory of the run; default sac_central_K<K>_s<seed>")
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
    # --- SAC
    n_envs: int = arg(1, "training envs (DummyVecEnv, one process)")
    learning_rate: float = arg(3e-4, "Adam learning rate (actor, critics, entropy coefficient)")
    buffer_size: int = arg(100_000, "replay buffer size (transitions)")
    learning_starts: int = arg(2_000, "uniform random actions for this many steps before learning")
    batch_size: int = arg(256, "minibatch size")
    tau: float = arg(0.005, "target network soft-update rate")
    gamma: float = arg(0.99, "discount factor")
    train_freq: int = arg(1, "env steps between gradient phases")
    gradient_steps: int = arg(1, "gradient steps per phase")
    ent_coef: str = arg("auto", "entropy coefficient: 'auto' (learned, SAC v2) or a number")
    features: str = arg(
        "flat", "network input: 'flat' (the observation) or 'magnified' (plus its soft sign)", ("flat", "magnified")
    )
    net_arch: tuple[int, ...] = arg((64, 64), "hidden layer sizes of the actor and critic MLPs")


def make_venv(args: Args, config):
    """DummyVecEnv of ``n_envs`` centralised envs, seeded train_env_seed(seed, i), with VecMonitor."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    venv = DummyVecEnv([lambda: make_gym_env(args, config) for _ in range(args.n_envs)])
    return VecMonitor(venv)


def make_model(args: Args, venv):
    from pathlib import Path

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
        tensorboard_log=str(Path(args.out) / "tensorboard"),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    venv.seed(train_env_seed(args.seed, 0))  # SAC(seed=) seeded the envs with `seed`; use the disjoint ones
    return model


def train(args: Args, argv: list[str] | None = None) -> dict:
    return run_training(
        args,
        algo="SAC",
        route="central",
        make_venv=make_venv,
        make_model=make_model,
        command=command_line("slass train sac", argv),
        argv=argv,
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv, prog="slass train sac", description=__doc__)
    train(args, argv)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
