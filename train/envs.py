"""The training envs: their configs from a script's args, their seeds, and the random-source
variants. Episodes vary the source only through the env's reset option
``source_position="random"`` (drawn by the core from the reset seed); spaces and
observation semantics are those of the plain envs.

Seeds: training env ``i`` of a run of seed ``s`` is seeded :func:`train_env_seed` ``=
2_000_000 + 1000 s + i`` once (later episodes continue that env's stream), disjoint from the
evaluation seeds (:mod:`train.evaluation`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from slass_env.envs.gym_env import SLASSEnv
from slass_env.envs.pz_env import SLASSParallelEnv
from slass_env.model.config import SLASSConfig

TRAIN_SEED_BASE = 2_000_000


def train_env_seed(seed: int, i: int = 0) -> int:
    """The seed of training env ``i`` of a run of seed ``seed`` (disjoint from eval seeds)."""
    if not 0 <= i < 1000:
        raise ValueError(f"at most 1000 training envs, got index {i}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return TRAIN_SEED_BASE + 1000 * int(seed) + int(i)


# ---------------------------------------------------------------------- configs
#: The reward fields of :class:`SLASSConfig` a script's args may set (an imitation script has none).
REWARD_FIELDS = ("reward_progress", "reward_success", "reward_separation", "reward_time", "reward_estimate")


def train_config(args: Any) -> SLASSConfig:
    """The training episodes' :class:`SLASSConfig` from a script's args."""
    return SLASSConfig(
        num_robots=args.num_robots,
        num_robot_particles=args.num_robot_particles,
        num_source_particles=args.num_source_particles,
        max_cycles=args.max_cycles,
        **{name: getattr(args, name) for name in REWARD_FIELDS if hasattr(args, name)},
        source_recovery=getattr(args, "source_recovery", False),
        source_min_distance=args.source_min_distance,
        agent_observation=getattr(args, "agent_observation", "indexed"),
    )


def eval_config(args: Any) -> SLASSConfig:
    """The evaluation episodes' config: the paper's (particle counts overridable), with the
    training's ``source_recovery``."""
    over: dict[str, Any] = {
        "agent_observation": getattr(args, "agent_observation", "indexed"),
        "source_recovery": getattr(args, "source_recovery", False),
    }
    if args.eval_num_robot_particles is not None:
        over["num_robot_particles"] = args.eval_num_robot_particles
    if args.eval_num_source_particles is not None:
        over["num_source_particles"] = args.eval_num_source_particles
    if args.num_robots in (1, 2, 3):
        return SLASSConfig.paper(args.num_robots, **over)
    return SLASSConfig(num_robots=args.num_robots, **over)


def check_configs(args: Any) -> None:
    """``ValueError`` if the training or the evaluation config of ``args`` is invalid."""
    train_config(args)
    eval_config(args)


# ---------------------------------------------------------------------- random sources
class MixedSourceChooser:
    """Each episode's source: the config's own with probability ``paper_fraction``, else
    ``"random"`` (drawn by the env's core from the reset seed). Its own generator is seeded
    from the reset seed, so a seeded training env replays the same choices."""

    def __init__(self, paper_fraction: float) -> None:
        if not 0.0 <= paper_fraction <= 1.0:
            raise ValueError(f"paper_fraction must be in [0, 1], got {paper_fraction!r}")
        self.paper_fraction = float(paper_fraction)
        self.rng: np.random.Generator | None = None

    def options(self, seed: int | None, options: dict | None) -> dict:
        """The reset options of the next episode (``source_position="random"`` or as given)."""
        if seed is not None or self.rng is None:
            self.rng = np.random.default_rng(None if seed is None else [int(seed), 0x50])
        opts = dict(options or {})
        if "source_position" not in opts and self.rng.uniform() >= self.paper_fraction:
            opts["source_position"] = "random"
        return opts


class RandomSourceEnv(gym.Wrapper):
    """``SLASS-v0`` whose source is drawn anew at most resets, through the reset option
    ``source_position="random"`` (the paper's own source with probability ``paper_fraction``).

    The paper's source is fixed at (100, 100); a policy trained only there can learn the
    heading (1, 1) and ignore the belief. Training on random sources makes it use the
    observation (the source estimate); spaces and observation semantics are unchanged.
    """

    def __init__(self, config: SLASSConfig, paper_fraction: float = 0.25, render_mode: str | None = None) -> None:
        super().__init__(SLASSEnv(render_mode=render_mode, config=config))
        self.chooser = MixedSourceChooser(paper_fraction)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        return self.env.reset(seed=seed, options=self.chooser.options(seed, options))


def random_source_parallel_env(config: SLASSConfig, paper_fraction: float = 0.25, reward_sharing: str = "team") -> Any:
    """The PettingZoo parallel env with the source drawn anew at most resets (as :class:`RandomSourceEnv`)."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class RandomSourceParallelEnv(BaseParallelWrapper):
        def __init__(self, env) -> None:
            super().__init__(env)
            self.chooser = MixedSourceChooser(paper_fraction)

        def reset(self, seed: int | None = None, options: dict | None = None):
            return self.env.reset(seed=seed, options=self.chooser.options(seed, options))

    return RandomSourceParallelEnv(SLASSParallelEnv(config=config, reward_sharing=reward_sharing))


# ---------------------------------------------------------------------- a script's training env
def make_gym_env(args: Any, config: SLASSConfig) -> gym.Env:
    """A centralised training env (random sources when ``args.randomize_source``)."""
    if args.randomize_source:
        return RandomSourceEnv(config, args.paper_source_fraction)
    return SLASSEnv(config=config)


def make_parallel_env(args: Any, config: SLASSConfig) -> Any:
    """A PettingZoo training env (random sources when ``args.randomize_source``)."""
    sharing = getattr(args, "reward_sharing", "team")
    if args.randomize_source:
        return random_source_parallel_env(config, args.paper_source_fraction, sharing)
    return SLASSParallelEnv(config=config, reward_sharing=sharing)
