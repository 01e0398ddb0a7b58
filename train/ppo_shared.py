"""PPO with one network shared by every robot, on the PettingZoo parallel env via SuperSuit.

    slass train ppo-shared --num-robots 2 --total-timesteps 400000
    python -m train.ppo_shared --help

Each robot is one "env" of the vector env (``supersuit.pettingzoo_env_to_vec_env_v1``
then ``concat_vec_envs_v1(..., num_cpus=0)``), so a rollout holds K samples per control
cycle and the network acts on one robot's observation at a time. SuperSuit's concat env
ignores ``PPO(seed=...)``: the run seeds torch/NumPy with ``set_random_seed`` and resets
each PettingZoo env with its own seed before learning. SuperSuit's SB3 wrapper folds
truncation into ``done``; :class:`SB3TruncationVecEnv` keeps it apart
(``TimeLimit.truncated``) so PPO bootstraps the value at the time limit.

CleanRL style: the config dataclass below lists every knob with one line of doc (each is
a ``--flag``); the script then builds the env, the model and the callbacks and learns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from train.common import arg, command_line, features_kwargs, make_parallel_env, parse_args, run_training, train_env_seed


@dataclass
class Args:
    # --- run
    seed: int = arg(0, "run seed: torch/NumPy/Python, and the training env seeds 2_000_000 + 1000 seed + i")
    total_timesteps: int = arg(400_000, "agent-steps to train for (SuperSuit counts each robot: K per control cycle)")
    out: str = arg("runs", "directory of the runs (TensorBoard logs, checkpoints, models, metadata)")
    run_name: str | None = arg(None, "sub-directory of the run; default ppo_shared_K<K>_s<seed>")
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
    reward_sharing: str = arg(
        "individual", "'team' (every robot gets the team reward) or 'individual' (own progress)", ("team", "individual")
    )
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
    n_envs: int = arg(1, "PettingZoo envs concatenated (each gives K agent-envs), one process")
    learning_rate: float = arg(3e-4, "Adam learning rate")
    n_steps: int = arg(1024, "rollout length per agent-env between updates (K * n_envs agent-envs)")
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


def _sb3_wrapper_class():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class SB3TruncationVecEnv(VecEnvWrapper):
        """SuperSuit's ConcatVecEnv for SB3, keeping truncation as ``info["TimeLimit.truncated"]``."""

        def __init__(self, venv):
            self.venv = venv
            self.num_envs = venv.num_envs
            self.observation_space = venv.observation_space
            self.action_space = venv.action_space
            self.render_mode = None
            self.reset_infos = []

        def reset(self):
            obs, self.reset_infos = self.venv.reset()
            return obs

        def reset_with_seed(self, seed: int):
            obs, self.reset_infos = self.venv.reset(seed=seed)  # agent-env i of PZ env p: seed + p
            return obs

        def step_async(self, actions):
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rews, terms, truncs, infos = self.venv.step_wait()
            dones = np.logical_or(terms, truncs)
            infos = list(infos)
            for i in np.flatnonzero(dones):
                infos[i] = dict(infos[i])
                infos[i]["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
            return obs, np.asarray(rews, dtype=np.float32), dones, infos

        def close(self):
            self.venv.close()

        def seed(self, seed=None):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

        def get_attr(self, attr_name, indices=None):
            if attr_name == "render_mode":
                return [None] * self.num_envs
            raise AttributeError(attr_name)

        def set_attr(self, attr_name, value, indices=None):
            raise AttributeError(attr_name)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            raise AttributeError(method_name)

        def getattr_recursive(self, name):
            raise AttributeError(name)

        def getattr_depth_check(self, name, already_found):
            return None

    return SB3TruncationVecEnv


def make_venv(args: Args, config):
    """K * n_envs agent-envs: SuperSuit's Markov vector env of each PettingZoo env, concatenated."""
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    par_env = make_parallel_env(args, config)
    markov = ss.pettingzoo_env_to_vec_env_v1(par_env)
    concat = ss.concat_vec_envs_v1(markov, args.n_envs, num_cpus=0, base_class="gymnasium")
    venv = _sb3_wrapper_class()(concat)
    # ConcatVecEnv.reset(seed=s) resets its PettingZoo env p with seed s + p (the copies are cloudpickled
    # from one env, so without this they would share one random stream); PPO's own first reset() continues.
    base = train_env_seed(args.seed, 0)
    for p, sub in enumerate(concat.vec_envs):
        sub.reset(seed=base + p)
    venv = VecMonitor(venv)  # episode returns in the logs stay the env's own
    if args.normalize_reward:  # observations are already normalised by the env: rewards only, nothing to save
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)
    return venv


def make_model(args: Args, venv):
    from pathlib import Path

    from stable_baselines3 import PPO
    from torch import nn

    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[args.activation]
    # seed=None: SuperSuit's concat env cannot take SB3's env.seed(); run_training's set_random_seed seeds torch.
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
        tensorboard_log=str(Path(args.out) / "tensorboard"),
        seed=None,
        device="cpu",
        verbose=0,
    )


def train(args: Args, argv: list[str] | None = None) -> dict:
    return run_training(
        args,
        algo="PPO",
        route="shared",
        make_venv=make_venv,
        make_model=make_model,
        command=command_line("slass train ppo-shared", argv),
        argv=argv,
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv, prog="slass train ppo-shared", description=__doc__)
    train(args, argv)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
