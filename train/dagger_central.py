"""DAgger, centralised: one network learns to act as the paper's MI controller does.

    slass train dagger --num-robots 1 --seed 0 --ship-as mi_imitation_K1
    python -m train.dagger_central --help

Imitation by DAgger (Ross, Gordon, Bagnell, AISTATS 2011). Round 0: the expert, the
paper's MI controller (``policies.make("mi")``, eqs. 10-12), drives ``demo_episodes``
training episodes and every observation is stored with its directions. After each round
the network (the actor of an SB3 PPO ``MlpPolicy``, so that the agent loads, ships and can
be fine-tuned as the PPO agents are) is fitted to all data so far (mean squared error on
the directions) and evaluated on the fixed evaluation seeds. Rounds 1 .. ``rounds``: the
network of the round before drives ``round_episodes`` episodes while MI labels every state
it visits, so that the data hold the states the network itself gets into (its own
mistakes), not only MI's. Episodes: the training config (random sources as the RL
scripts'), seeded as :func:`train.imitation.episode_seed` says. The network reads the same
observation as every learned agent (the belief's summary); the expert reads the whole
belief (the particles), which is what makes imitating it worth a network: a decision costs
microseconds instead of MI's milliseconds.

CleanRL style: the config dataclass below lists the script's knobs with one line of doc
(each is a ``--flag``) on top of the shared run / episode / evaluation / network sections
(:mod:`train.args`). The run resumes round by round (``--resume``): each finished round's
data and network are kept in ``<out>/<run_name>/rounds``, with the settings that made them
(``rounds/config.json``; a resume with other ones is refused, naming the flags; more
``--rounds`` continue a run, other evaluation settings evaluate its rounds again). Without
``--resume`` a run starts afresh.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Never

import gymnasium as gym
import numpy as np

from train.args import EpisodeArgs, EvalSetArgs, NetArgs, RunBase, features_kwargs
from train.envs import check_configs, eval_config, train_config
from train.flags import arg, check_choices, check_paths, check_ranges, parse_args
from train.imitation import (
    MAX_EPISODES,
    MAX_ROUNDS,
    EpisodeTask,
    collect,
    episode_seed,
    fit_actor,
    learner_options,
)
from train.ppo import ACTIVATIONS, activation_class
from train.record import lock_run, read_json_object, write_json

PROG = "slass train dagger"

#: The settings a round's data and network depend on: a resumed run must have the same ones.
ROUND_FIELDS = (
    "seed",
    "num_robots",
    "num_robot_particles",
    "num_source_particles",
    "max_cycles",
    "source_recovery",
    "randomize_source",
    "paper_source_fraction",
    "source_min_distance",
    "demo_episodes",
    "round_episodes",
    "epochs",
    "learning_rate",
    "batch_size",
    "activation",
    "features",
    "net_arch",
)
#: What a round's evaluation record holds besides the evaluation itself (kept when it is evaluated again).
ROUND_INFO = ("round", "timestep", "fit_loss", "driver", "driver_success_rate", "round_seconds")
#: The same for the shared network's script (:mod:`train.dagger_shared`), when its args have them.
EXTRA_ROUND_FIELDS = ("agent_observation", "team_sizes")


@dataclass
class Args(RunBase, EpisodeArgs, EvalSetArgs, NetArgs):
    """DAgger (imitation of MI)."""

    demo_episodes: int = arg(400, "round 0: episodes driven by the expert (MI), each cycle labelled")
    rounds: int = arg(2, "rounds after round 0: the network drives, the expert labels every state it visits")
    round_episodes: int = arg(300, "episodes of each round after round 0")
    epochs: int = arg(30, "passes over all the data so far, after each round")
    learning_rate: float = arg(1e-3, "Adam learning rate of the fit")
    batch_size: int = arg(256, "minibatch size of the fit")
    workers: int = arg(2, "processes collecting the episodes (the data do not depend on it)")
    activation: str = arg("tanh", "hidden activation", ACTIVATIONS)
    n_eval_episodes: int = arg(50, "evaluation episodes on the paper's source, after each round (picks the best)")
    n_eval_random_source: int = arg(50, "evaluation episodes on random sources, after each round")


def check_args(args: Args) -> None:
    """``ValueError`` naming the flag for values the generic checks do not cover."""
    check_configs(args)
    for name, low, high in (
        ("demo_episodes", 1, MAX_EPISODES),
        ("rounds", 0, MAX_ROUNDS - 1),
        ("round_episodes", 1, MAX_EPISODES),
        ("epochs", 1, None),
        ("workers", 1, 64),
    ):
        value = getattr(args, name)
        if not low <= value or (high is not None and value > high):
            bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
            raise ValueError(f"--{name.replace('_', '-')} must be {bound}, got {value!r}")


def make_model(args: Args, config: Any, route: str = "central") -> Any:
    """A PPO ``MlpPolicy`` model for the spaces of ``config`` (its actor is what is fitted):
    the centralised env's, or (``route="shared"``) one robot's of the PettingZoo env."""
    from stable_baselines3 import PPO

    from slass_env.envs.gym_env import SLASSEnv
    from slass_env.envs.pz_env import SLASSParallelEnv

    act = activation_class(args.activation)
    kwargs = dict(**features_kwargs(args), net_arch=list(args.net_arch), activation_fn=act, log_std_init=-0.5)
    if route == "central":
        env: gym.Env = SLASSEnv(config=config)
    else:  # the spaces of one robot (the model is fitted, never stepped: no env to run)
        robot = SLASSParallelEnv(config=config)
        env = SpacesOnly(robot.observation_space("robot_0"), robot.action_space("robot_0"))
    return PPO("MlpPolicy", env, policy_kwargs=kwargs, seed=args.seed, device="cpu", verbose=0)


class SpacesOnly(gym.Env):
    """An env that has only spaces: what SB3 reads to build a policy it never steps."""

    def __init__(self, observation_space: Any, action_space: Any) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Never:  # pragma: no cover
        raise NotImplementedError("an imitation model is fitted, not stepped")

    def step(self, action: Any) -> Never:  # pragma: no cover - never stepped
        raise NotImplementedError("an imitation model is fitted, not stepped")


def episode_configs(config: Any, sizes: list[int] | None, counts: tuple = (None, None)) -> list:
    """The training episodes' configs: ``config`` alone, or one per team size of ``sizes``
    (in turn; a size listed twice gets twice the episodes) with the particle counts
    ``counts`` (M_r, M_s; None: the paper's preset for that K, as ``--num-robot-particles``)."""
    if not sizes:
        return [config]
    m_r, m_s = counts
    return [
        config
        if k == config.num_robots
        else config.replace(num_robots=k, num_robot_particles=m_r, num_source_particles=m_s)
        for k in sizes
    ]


def round_tasks(
    args: Args, config: Any, round_: int, learner: Path | None, route: str = "central", sizes: list[int] | None = None
) -> list[EpisodeTask]:
    """The episodes of round ``round_`` (round 0: the expert drives; later: ``learner``);
    with team ``sizes``, episode ``e`` has the ``e % len(sizes)``-th size."""
    n = args.demo_episodes if round_ == 0 else args.round_episodes
    configs = episode_configs(config, sizes, (args.num_robot_particles, args.num_source_particles))
    return [
        EpisodeTask(
            config=configs[e % len(configs)],
            seed=episode_seed(args.seed, round_, e),
            randomize_source=args.randomize_source,
            paper_source_fraction=args.paper_source_fraction,
            learner=None if learner is None else str(learner),
            route=route,
        )
        for e in range(n)
    ]


def _round_settings(args: Args) -> dict:
    names = ROUND_FIELDS + tuple(f for f in EXTRA_ROUND_FIELDS if hasattr(args, f))
    return {name: list(v) if isinstance(v := getattr(args, name), tuple) else v for name in names}


def _check_round_settings(rounds_dir: Path, args: Args) -> None:
    """``ValueError`` naming the flags whose values differ from those of the finished rounds."""
    path = rounds_dir / "config.json"
    if not path.exists():
        return
    before, now = read_json_object(path, "--resume: the rounds' settings"), _round_settings(args)
    names = list(now) + [k for k in before if k not in now]  # a run of the other script has other fields
    changed = [
        f"--{k.replace('_', '-')} {before.get(k)!r} (now {now.get(k)!r})" for k in names if before.get(k) != now.get(k)
    ]
    if changed:
        raise ValueError(
            f"--resume: the finished rounds in {rounds_dir} were made with {', '.join(changed)}; "
            "resume with those values, or start afresh without --resume"
        )


def _save_round(rounds_dir: Path, r: int, data: dict, model: Any, result: dict) -> None:
    """A finished round: its data, the network fitted after it and its evaluation (the
    network's file last, written whole: a round counts as finished once it exists)."""
    import torch

    np.savez(rounds_dir / f"data_{r}.tmp.npz", **data)
    (rounds_dir / f"data_{r}.tmp.npz").replace(rounds_dir / f"data_{r}.npz")
    write_json(rounds_dir / f"eval_{r}.json", result)
    torch.save(model.policy.state_dict(), rounds_dir / f"policy_{r}.tmp.pt")
    (rounds_dir / f"policy_{r}.tmp.pt").replace(rounds_dir / f"policy_{r}.pt")


def _evaluate(model: Any, eval_sets: list, route: str = "central") -> dict:
    """The network's evaluation on ``eval_sets`` (score 0 without any): the central network
    raw, the shared one as it is deployed and drives its rounds (projection and approach
    slots from K = 2 on: without the slots its robots crowd at the stop ring from K = 4 on)."""
    from train.evaluation import evaluate

    if not eval_sets:
        return {"score": 0.0}
    options = (lambda k: learner_options(route, k)) if route == "shared" else None
    return evaluate(model, route, eval_sets, policy_options=options)


def _eval_sets(args: Args, sizes: list[int] | None) -> list:
    """The evaluation sets at ``--num-robots`` (``paper``, ``random_source``) and, with team
    ``sizes``, the same at every other size (``paper_K<k>``, ...; the score pools them all)."""
    from train.evaluation import common_eval_sets

    out = []
    for k in dict.fromkeys([args.num_robots, *(sizes or [])]):
        sets = common_eval_sets(args if k == args.num_robots else dataclasses.replace(args, num_robots=k))
        out += [s if k == args.num_robots else dataclasses.replace(s, name=f"{s.name}_K{k}") for s in sets if s.seeds]
    return out


def _finished_rounds(rounds_dir: Path) -> int:
    """The number of rounds 0, 1, ... whose data and network are on disk."""
    r = 0
    while all((rounds_dir / f"{kind}_{r}.{ext}").exists() for kind, ext in (("data", "npz"), ("policy", "pt"))):
        r += 1
    return r


def train(
    args: Args,
    argv: list[str] | None = None,
    *,
    route: str = "central",
    sizes: list[int] | None = None,
    prog: str = PROG,
) -> dict:
    """Collect, fit and evaluate round by round; save the agents and the run record.

    ``route="shared"`` (:mod:`train.dagger_shared`): one network per robot, on the episodes
    of every team size of ``sizes`` in turn, evaluated at each."""
    import torch
    from tqdm import tqdm

    from policies.learned.format import save_agent
    from train.record import run_metadata, write_record
    from train.run import command_line, seed_everything

    for check in (check_ranges, check_paths, check_choices, check_args):  # ValueError before any write
        check(args)
    seed_everything(args.seed, args.torch_deterministic)
    run_name = args.run_name or f"dagger_{route}_K{args.num_robots}_s{args.seed}"
    config = train_config(args)
    run_dir = Path(args.out) / run_name
    run_lock = lock_run(run_dir)  # before anything in the run changes; held until this function returns
    rounds_dir = run_dir / "rounds"
    if args.resume:
        _check_round_settings(rounds_dir, args)
    elif rounds_dir.exists():  # a fresh run: no round of an earlier one counts
        shutil.rmtree(rounds_dir)
    rounds_dir.mkdir(parents=True, exist_ok=True)
    write_json(rounds_dir / "config.json", _round_settings(args))
    model = make_model(args, config, route)
    eval_sets = _eval_sets(args, sizes)

    done = _finished_rounds(rounds_dir) if args.resume else 0
    data: list[dict] = []
    history: list[dict] = []
    eval_key = {  # what a result was measured on
        "sets": {e.name: [e.seeds[0], e.seeds[-1]] for e in eval_sets},
        "config": eval_config(args).to_dict(),
        "source_min_distance": args.source_min_distance,
        **({"configs": {e.name: e.config.to_dict() for e in eval_sets}} if sizes else {}),
        **(
            {"policy_options": {e.name: learner_options(route, e.config.num_robots) for e in eval_sets}}
            if route == "shared"
            else {}
        ),
    }
    for r in range(done):  # a resumed run: the finished rounds' data, evaluations and networks
        with np.load(rounds_dir / f"data_{r}.npz") as z:
            data.append({k: z[k] for k in z.files})
        result = read_json_object(rounds_dir / f"eval_{r}.json", f"--resume: round {r}'s evaluation")
        model.policy.load_state_dict(torch.load(rounds_dir / f"policy_{r}.pt", weights_only=True))
        if result.get("eval_seeds") != eval_key:  # other evaluation settings now: that round's network again
            kept = {k: result[k] for k in ROUND_INFO if k in result}  # every set's old result goes
            result = {**_evaluate(model, eval_sets, route), **kept, "eval_seeds": eval_key}
            write_json(rounds_dir / f"eval_{r}.json", result)
        history.append(result)
    seconds_before = sum(h.get("round_seconds", 0.0) for h in history)

    t0 = time.perf_counter()
    for r in range(done, args.rounds + 1):
        t_round = time.perf_counter()
        learner = None
        if r > 0:  # the network of the round before drives
            meta = {"num_robots": args.num_robots, "train_env_config": {"agent_observation": config.agent_observation}}
            learner = save_agent(model, rounds_dir / f"learner_{r}.pt", meta, route)
        tasks = round_tasks(args, config, r, learner, route, sizes)
        with tqdm(total=len(tasks), desc=f"{run_name} round {r}", disable=not args.progress) as bar:
            episodes = collect(tasks, args.workers, progress=bar.update)
        data.append(
            {
                "observations": np.concatenate([e.observations for e in episodes]),
                "labels": np.concatenate([e.labels for e in episodes]),
                "success": np.array([e.success for e in episodes]),
                "seeds": np.array([t.seed for t in tasks]),
            }
        )
        rng = np.random.default_rng([args.seed, r])
        loss = fit_actor(
            model.policy,
            np.concatenate([d["observations"] for d in data]),
            np.concatenate([d["labels"] for d in data]),
            epochs=args.epochs,
            learning_rate=args.learning_rate,
            batch_size=args.batch_size,
            rng=rng,
        )
        result = _evaluate(model, eval_sets, route)
        result.update(
            eval_seeds=eval_key,
            round=r,
            timestep=int(sum(len(d["labels"]) for d in data)),
            fit_loss=loss,
            driver="mi" if r == 0 else "network",
            driver_success_rate=float(np.mean(data[-1]["success"])),
            round_seconds=round(time.perf_counter() - t_round, 1),
        )
        history.append(result)
        _save_round(rounds_dir, r, data[-1], model, result)
        shown = {k: v for k, v in result.items() if k != "eval_seeds"}
        print(f"[{run_name} round {r}] " + json.dumps(shown), file=sys.stderr)
    train_seconds = seconds_before + time.perf_counter() - t0
    model.num_timesteps = history[-1]["timestep"]  # the labelled steps of every round (a resumed run's too)

    best = max(range(len(history)), key=lambda i: history[i]["score"]) if eval_sets else len(history) - 1
    best_state = torch.load(rounds_dir / f"policy_{best}.pt", weights_only=True) if eval_sets else None
    evals = SimpleNamespace(eval_sets=eval_sets, history=history, best_timestep=history[best]["timestep"])
    shipped = "best" if args.ship_model == "best" and eval_sets else "final"  # no evaluation: the last round
    metadata = run_metadata(
        args,
        name=args.ship_as or run_name,
        algo="DAgger",
        route=route,
        model=model,
        config=config,
        eval_cb=evals,
        shipped=shipped,
        command=command_line(prog, argv),
        argv=argv,
        seconds=(train_seconds, train_seconds),
    )
    metadata["timesteps_meaning"] = "labelled control cycles (env steps of every round, expert- and network-driven)"
    metadata["expert"] = "mi"
    metadata["train_env_seeds"] = None
    metadata["reward"] = None  # imitation: no reward
    metadata["machine"]["note"] = f"shared 2-core machine, {args.workers} process(es) collecting the episodes"
    metadata["episode_seeds"] = {
        f"round_{r}": [episode_seed(args.seed, r, 0), int(d["seeds"][-1])] for r, d in enumerate(data)
    }
    if sizes:
        metadata["team_sizes"] = list(sizes)
        # how it was evaluated and drove its rounds (policies.make("sb3", model=...) runs it raw unless told)
        metadata["policy_options"] = {"K = 1": learner_options(route, 1), "K >= 2": learner_options(route, 2)}
        metadata["timesteps_meaning"] = "labelled robot-cycles (one per moving robot and cycle, every round)"
    metadata["best_round"] = best
    metadata["finished_rounds_at_start"] = done or None  # a resumed run: the rounds it found done
    model_path = write_record(run_dir, model, metadata, best_state, args.ship_as)
    print(
        f"{run_name}: {model.num_timesteps} labelled steps in {train_seconds:.0f} s; model {model_path}",
        file=sys.stderr,
    )
    run_lock.close()
    return {"model": model, "run_dir": run_dir, "model_path": model_path, "metadata": metadata}


def parse(argv: list[str] | None = None) -> Args:
    """The run's config from its flags; exit 2 with the usage line on bad ones."""
    return parse_args(Args, argv, prog=PROG, description=__doc__, check=check_args)


def main(argv: list[str] | None = None) -> int:
    train(parse(argv), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
