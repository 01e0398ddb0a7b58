"""The config sections every training script shares, written once: run, environment,
evaluation and network (the imitation script, which has no rewards, timesteps or vector
env, takes the :class:`RunBase`, :class:`EpisodeArgs` and :class:`EvalSetArgs` parts). A script's ``Args``
inherits them and adds its algorithm's knobs (overriding a shared default where it
differs, e.g. ``total_timesteps``); each field is a ``--flag`` with its one-line doc
(:mod:`train.flags`).
"""

from __future__ import annotations

from dataclasses import dataclass

from train.flags import arg


@dataclass
class RunBase:
    """Run: seed, output, shipping."""

    seed: int = arg(0, "run seed: torch/NumPy/Python, and the training env seeds 2_000_000 + 1000 seed + i")
    out: str = arg("runs", "directory of the runs (TensorBoard logs, checkpoints, models, metadata)")
    run_name: str | None = arg(None, "sub-directory of the run; default <algo>_<route>_K<K>_s<seed>")
    ship_as: str | None = arg(None, "also copy the agent and its metadata to policies/learned/models/<name>.pt/.json")
    ship_model: str = arg("best", "which model to ship: 'best' (eval score) or 'final'", ("best", "final"))
    progress: bool = arg(True, "show a tqdm progress bar")
    torch_deterministic: bool = arg(True, "torch.use_deterministic_algorithms (same seed -> same weights)")
    resume: bool = arg(False, "continue the run in <out>/<run_name> from its latest checkpoint (if any)")


@dataclass
class RunArgs(RunBase):
    """Run: length and checkpoints (RL)."""

    total_timesteps: int = arg(200_000, "env steps (control cycles) to train for")
    checkpoint_freq: int = arg(50_000, "save a checkpoint every this many timesteps (0: never)")


@dataclass
class EpisodeArgs:
    """Environment (training episodes)."""

    num_robots: int = arg(2, "K, number of robots")
    num_robot_particles: int | None = arg(None, "M_r of the training filter (None: the paper's preset for K)")
    num_source_particles: int | None = arg(None, "M_s of the training filter (None: the paper's preset for K)")
    max_cycles: int = arg(500, "episode length limit (cycles)")
    source_recovery: bool = arg(
        False, "the filters' recovery from a run-away source estimate in training and evaluation (beyond the paper)"
    )
    randomize_source: bool = arg(True, "draw the source anew each training episode (else always the paper's)")
    paper_source_fraction: float = arg(0.25, "with randomize_source: share of episodes with the paper's source")
    source_min_distance: float = arg(20.0, "with randomize_source: minimum distance source - robot starts (m)")


@dataclass
class EnvArgs(EpisodeArgs):
    """Rewards and training envs (RL)."""

    reward_progress: float = arg(1.0, "reward per metre of mean progress toward the source")
    reward_success: float = arg(10.0, "bonus when every robot has stopped at the source")
    reward_separation: float = arg(0.0, "penalty per robot pair closer than d_min, per cycle")
    reward_time: float = arg(0.0, "penalty per cycle")
    reward_estimate: float = arg(0.0, "reward per metre the belief's source estimate gets closer to the true source")
    num_envs: int = arg(16, "training envs, advanced together (one process)")
    vec_env: str = arg(
        "batched",
        "'batched': the native batched vector env (one array computation for all envs); 'dummy': one env "
        "after the other (SB3 DummyVecEnv, or SuperSuit for ppo-shared), as in 0.1",
        ("batched", "dummy"),
    )


@dataclass
class EvalSetArgs:
    """Evaluation (the paper's config, fixed seeds 1_000_000 + j)."""

    n_eval_episodes: int = arg(10, "evaluation episodes on the paper's source")
    n_eval_random_source: int = arg(10, "evaluation episodes on random sources (with randomize_source)")
    eval_num_robot_particles: int | None = arg(None, "M_r of the evaluation filter (None: the paper's)")
    eval_num_source_particles: int | None = arg(None, "M_s of the evaluation filter (None: the paper's)")


@dataclass
class EvalArgs(EvalSetArgs):
    """Evaluation frequency (RL)."""

    eval_freq: int = arg(25_000, "evaluate every this many timesteps (0: never)")


@dataclass
class NetArgs:
    """Network."""

    features: str = arg(
        "flat", "network input: 'flat' (the observation) or 'magnified' (plus its soft sign)", ("flat", "magnified")
    )
    net_arch: tuple[int, ...] = arg((64, 64), "hidden layer sizes of the MLPs (policy and value, or actor and critics)")


def features_kwargs(args: NetArgs) -> dict:
    """policy_kwargs selecting the network input (``args.features``)."""
    if args.features == "flat":
        return {}
    if args.features == "magnified":
        from train.features import MagnifiedObs

        return {"features_extractor_class": MagnifiedObs}
    raise ValueError(f"features must be 'magnified' or 'flat', got {args.features!r}")
