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

CleanRL style, as :mod:`train.ppo_central`: ``Args`` adds this script's knobs (one line
of doc each, a ``--flag`` each) to the shared sections and PPO's; then the env, the model,
and :func:`train.run.run_training`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Never

import numpy as np

from slass_env.model.config import SLASSConfig
from train.args import EnvArgs, EvalArgs, RunArgs
from train.envs import check_configs, make_parallel_env, train_env_seed
from train.flags import arg, parse_args
from train.ppo import PPOArgs, make_ppo, monitor_and_normalize
from train.run import run_training

PROG = "slass train ppo-shared"


@dataclass
class Args(RunArgs, EnvArgs, EvalArgs, PPOArgs):
    """PPO with one network shared by every robot."""

    total_timesteps: int = arg(400_000, "agent-steps to train for (SuperSuit counts each robot: K per control cycle)")
    n_steps: int = arg(128, "rollout length per agent-env between updates (K * num_envs agent-envs)")
    agent_observation: str = arg(
        "indexed",
        "per-robot observation: 'indexed' (the others in index order; one K) or 'neighbours' (the 4 nearest, any K)",
        ("indexed", "neighbours"),
    )
    reward_sharing: str = arg(
        "individual", "'team' (every robot gets the team reward) or 'individual' (own progress)", ("team", "individual")
    )
    team_sizes: str = arg(
        "",
        "comma-separated team sizes K to train on at once (e.g. '1,2,3,4,5'; num_envs envs of each, with "
        "--agent-observation neighbours and the batched env); '' trains on --num-robots alone",
    )


def team_sizes(args: Args) -> list[int]:
    """The K of ``--team-sizes`` (``[args.num_robots]`` when empty).

    Raises:
        ValueError: naming ``team_sizes`` for a bad list, or for one without the
            ``neighbours`` observation or the batched env, or without ``--num-robots``
            (the K the evaluations during training run at).
    """
    if not args.team_sizes.strip():
        return [args.num_robots]
    try:
        ks = list(dict.fromkeys(int(x) for x in args.team_sizes.split(",") if x.strip()))
    except ValueError:
        raise ValueError(f"team_sizes: expected comma-separated integers, got {args.team_sizes!r}") from None
    if not ks or min(ks) < 1:
        raise ValueError(f"team_sizes: expected positive integers, got {args.team_sizes!r}")
    if args.agent_observation != "neighbours" or args.vec_env != "batched":
        raise ValueError("team_sizes: several team sizes need --agent-observation neighbours and --vec-env batched")
    if args.num_robots not in ks:
        raise ValueError(f"team_sizes: must include --num-robots ({args.num_robots}), the K of the evaluations")
    return ks


def check_args(args: Args) -> None:
    """The configs of ``args`` and its ``--team-sizes``: ``ValueError`` naming the field."""
    check_configs(args)
    team_sizes(args)


def _sb3_wrapper_class():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class SB3TruncationVecEnv(VecEnvWrapper):
        """SuperSuit's ConcatVecEnv for SB3, keeping truncation as ``info["TimeLimit.truncated"]``."""

        def __init__(self, venv) -> None:
            self.venv = venv
            self.num_envs = venv.num_envs
            self.observation_space = venv.observation_space
            self.action_space = venv.action_space
            self.render_mode = None
            self.reset_infos = []

        def reset(self):
            obs, self.reset_infos = self.venv.reset()  # type: ignore[assignment]  # SuperSuit's: obs, infos
            return obs

        def reset_with_seed(self, seed: int):
            # self.venv: SuperSuit's vector env (reset(seed) -> obs, infos), not SB3's VecEnv
            obs, self.reset_infos = self.venv.reset(seed=seed)  # type: ignore[call-arg,assignment]  # seed + p: env p
            return obs

        def step_async(self, actions) -> None:
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rews, terms, truncs, infos = self.venv.step_wait()  # type: ignore[misc]  # SuperSuit's: 5 values
            dones = np.logical_or(terms, truncs)
            infos = list(infos)
            for i in np.flatnonzero(dones):
                infos[i] = dict(infos[i])
                infos[i]["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
            return obs, np.asarray(rews, dtype=np.float32), dones, infos

        def close(self) -> None:
            self.venv.close()

        def seed(self, seed=None):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

        def get_attr(self, attr_name, indices=None):
            if attr_name == "render_mode":
                return [None] * self.num_envs
            raise AttributeError(attr_name)

        def set_attr(self, attr_name, value, indices=None) -> Never:
            raise AttributeError(attr_name)

        def env_method(self, method_name, *args, indices=None, **kwargs) -> Never:
            raise AttributeError(method_name)

        def getattr_recursive(self, name) -> Never:
            raise AttributeError(name)

        def getattr_depth_check(self, name, already_found) -> None:
            return None

    return SB3TruncationVecEnv


def make_venv(args: Args, config: SLASSConfig) -> Any:
    """K * num_envs agent-envs: the batched env's robots as one batch (``--vec-env batched``),
    or SuperSuit's Markov vector env of each PettingZoo env, concatenated (``dummy``)."""
    if args.vec_env == "batched":
        from train.sb3_vec_env import mixed_source_hook, mixed_teams_vec_env, sb3_agents_vec_env

        venvs = []
        for k in team_sizes(args):  # the training particle counts for every K
            cfg = config if k == config.num_robots else config.replace(
                num_robots=k,
                num_robot_particles=config.num_robot_particles,
                num_source_particles=config.num_source_particles,
            )  # fmt: skip
            hook = mixed_source_hook(args.num_envs, args.paper_source_fraction) if args.randomize_source else None
            venvs.append(sb3_agents_vec_env(args.num_envs, cfg, reward_sharing=args.reward_sharing, options_hook=hook))
        venv = venvs[0] if len(venvs) == 1 else mixed_teams_vec_env(venvs)
        venv.seed(train_env_seed(args.seed, 0))  # env p gets train_env_seed(seed, 0) + p
        return monitor_and_normalize(args, venv)
    import supersuit as ss

    par_env = make_parallel_env(args, config)
    markov = ss.pettingzoo_env_to_vec_env_v1(par_env)
    concat = ss.concat_vec_envs_v1(markov, args.num_envs, num_cpus=0, base_class="gymnasium")
    venv = _sb3_wrapper_class()(concat)
    # ConcatVecEnv.reset(seed=s) resets its PettingZoo env p with seed s + p (the copies are cloudpickled
    # from one env, so without this they would share one random stream); PPO's own first reset() continues.
    base = train_env_seed(args.seed, 0)
    for p, sub in enumerate(concat.vec_envs):
        sub.reset(seed=base + p)
    return monitor_and_normalize(args, venv)


def make_model(args: Args, venv: Any) -> Any:
    # seed=None: SuperSuit's concat env cannot take SB3's env.seed(); run_training's set_random_seed seeds torch.
    return make_ppo(args, venv, seed=None)


def train(args: Args, argv: list[str] | None = None) -> dict:
    return run_training(
        args, algo="PPO", route="shared", make_venv=make_venv, make_model=make_model, prog=PROG, argv=argv
    )


def parse(argv: list[str] | None = None) -> Args:
    """The run's config from its flags; exit 2 with the usage line on bad ones."""
    return parse_args(Args, argv, prog=PROG, description=__doc__, check=check_args)


def main(argv: list[str] | None = None) -> int:
    train(parse(argv), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
