"""Imitation of an expert policy: labelled episodes, and the fit of a network to them.

The pieces of :mod:`train.dagger_central` and :mod:`train.dagger_shared`:
:func:`labelled_episode` runs one training episode driven by the expert or by the network
being trained (the learner) and stores, for every cycle, the observation and the *expert's*
directions for it (DAgger: Ross, Gordon, Bagnell, AISTATS 2011): a central network's
observation with every robot's directions, or (``route="shared"``) each moving robot's own
observation with its own direction, one row per robot and cycle; :func:`collect` runs many
in worker processes (the local pool of :mod:`slass_env.parallel`), in the order of their
seeds whatever the number of workers;
:func:`fit_actor` fits the actor of an SB3
``MlpPolicy`` (its mean action) to the labels by mean squared error.

Episode seeds: episode ``e`` of round ``r`` of a run of seed ``s`` is reset with
:func:`episode_seed` ``= 3_000_000 + 100_000 s + 10_000 r + e`` (r < 10, e < 10,000),
disjoint from the RL training envs' (2_000_000 + 1000 s + i, for RL seeds below 1000), the
evaluation's (1_000_000 + j and 1_500_000 + j, for fewer than 500,000 episodes) and the
reports' (0 .. N-1).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from slass_env.model.config import SLASSConfig

EPISODE_SEED_BASE = 3_000_000
MAX_ROUNDS = 10
MAX_EPISODES = 10_000
#: The networks' routes: one for the team (central) or one per robot, shared by all (shared).
ROUTES = ("central", "shared")


def episode_seed(seed: int, round_: int, episode: int) -> int:
    """The reset seed of episode ``episode`` of round ``round_`` of a run of seed ``seed``."""
    if not 0 <= round_ < MAX_ROUNDS or not 0 <= episode < MAX_EPISODES or seed < 0:
        raise ValueError(
            f"need seed >= 0, 0 <= round < {MAX_ROUNDS}, 0 <= episode < {MAX_EPISODES}; got {seed}, {round_}, {episode}"
        )
    return EPISODE_SEED_BASE + 100_000 * int(seed) + 10_000 * int(round_) + int(episode)


@dataclass(frozen=True)
class EpisodeTask:
    """One labelled episode: its config, reset seed, source mixing, the learner's agent
    file (None: the expert drives) and the network's route (``"central"``: one observation
    and the team's directions a cycle; ``"shared"``: one row per moving robot)."""

    config: SLASSConfig
    seed: int
    randomize_source: bool
    paper_source_fraction: float
    learner: str | None = None
    route: str = "central"

    def __post_init__(self) -> None:
        if self.route not in ROUTES:
            raise ValueError(f"route must be one of {ROUTES}, got {self.route!r}")


@dataclass
class Labelled:
    """A labelled episode: observations (T, D) float32, the expert's directions (T, 2K)
    float32 (shared route: (R, D) per-robot observations and (R, 2) directions, a row per
    moving robot and cycle), and whether the driver reached the source."""

    observations: np.ndarray
    labels: np.ndarray
    success: bool


_EXPERT: list = []  # per process: the expert, made once
_LEARNER: dict = {}  # per process: the current round's learner, by its file's identity


def learner_options(route: str, num_robots: int) -> dict:
    """How a learner drives (as it is deployed): the d_min projection at MI's 1 m margin from
    K = 2 on, and for the shared network MI's approach slots too (:mod:`policies.approach`)."""
    team = num_robots > 1
    return {"project": team, "separation_margin": 1.0, **({"approach": True} if route == "shared" and team else {})}


def _policies(learner: str | None, num_robots: int, route: str) -> tuple[Any, Any]:
    from policies import make

    if not _EXPERT:
        _EXPERT.append(make("mi"))
    if learner is None:
        return _EXPERT[0], None
    stat = os.stat(learner)  # a path written again is another network
    key = (learner, stat.st_mtime_ns, stat.st_size, num_robots, route)
    if key not in _LEARNER:
        if len(_LEARNER) >= 8:  # one round's learner, at a few team sizes
            _LEARNER.clear()
        _LEARNER[key] = make("sb3", model=learner, **learner_options(route, num_robots))
    return _EXPERT[0], _LEARNER[key]


def labelled_episode(task: EpisodeTask) -> Labelled:
    """Run one episode of ``task``: the expert (MI) or the learner drives; every cycle's
    observation is stored with the expert's directions for it (shared route: every moving
    robot's own observation with its own direction; stopped robots have none to learn)."""
    from policies import Decision
    from slass_env.envs.gym_env import SLASSEnv
    from train.envs import RandomSourceEnv

    expert, learner = _policies(task.learner, task.config.num_robots, task.route)
    config = expert.episode_config(task.config)
    env = RandomSourceEnv(config, task.paper_source_fraction) if task.randomize_source else SLASSEnv(config=config)
    obs, _ = env.reset(seed=task.seed)
    episode_config = cast(SLASSEnv, env.unwrapped).config
    expert.reset(episode_config, seed=task.seed)
    if learner is not None:
        learner.reset(episode_config, seed=task.seed)
    observations, labels = [], []
    while True:
        decision = Decision.from_env(env.unwrapped, obs)
        label = np.asarray(expert.act(decision), dtype=float)
        action = label if learner is None else np.asarray(learner.act(decision), dtype=float)
        if task.route == "central":
            observations.append(np.array(obs, dtype=np.float32))
            labels.append(label.ravel().astype(np.float32))
        else:
            for r in np.flatnonzero(~decision.stopped):
                observations.append(np.array(decision.agent_observations[r], dtype=np.float32))
                labels.append(label[r].astype(np.float32))
        obs, _, terminated, truncated, info = env.step(action.ravel())
        if terminated or truncated:
            env.close()
            # rows at the first cycle at least: no robot starts stopped (SLASSConfig refuses starts
            # within the stop radius; random sources keep source_min_distance)
            return Labelled(np.stack(observations), np.stack(labels), bool(info.get("is_success", False)))


_SET_UP: list = []  # per process: the collector's one torch thread, set once


def _collect_one(job: tuple[int, EpisodeTask]) -> tuple[int, Labelled | None, str]:
    """A collecting worker's job (on :func:`slass_env.parallel.run_pool`, whose workers die
    with their trainer): episode ``i``'s labels, or what it raised (its traceback), by index."""
    import traceback

    if not _SET_UP:
        import torch

        torch.set_num_threads(1)
        _SET_UP.append(True)
    i, task = job
    try:
        return i, labelled_episode(task), ""
    except Exception:  # raised again in the trainer, with this traceback
        return i, None, traceback.format_exc()


def _worker_died(job: tuple[int, EpisodeTask], reason: str) -> tuple[int, None, str]:
    return job[0], None, reason


def collect(tasks: list[EpisodeTask], workers: int, progress: Any = None) -> list[Labelled]:
    """The labelled episodes of ``tasks``, in their order, from ``workers`` spawn-started
    processes (1: in this process) of the local pool of :func:`slass_env.parallel.run_pool`
    (one BLAS / torch thread each; a worker that dies mid-episode costs only that episode, run
    again in a fresh worker). An episode that raises, or whose worker keeps dying, stops the
    collection with a ``RuntimeError`` naming it. ``progress``: called with 1 after each episode."""
    if workers <= 1:
        out = []
        for t in tasks:
            out.append(labelled_episode(t))
            if progress is not None:
                progress(1)
        return out
    from slass_env.parallel import run_pool

    episodes: list[Labelled | None] = [None] * len(tasks)
    jobs = list(enumerate(tasks))
    label = lambda job: f"episode {job[0]} (seed {job[1].seed})"  # noqa: E731
    for i, episode, error in run_pool(_collect_one, jobs, workers, failed=_worker_died, label=label):
        if episode is None:
            raise RuntimeError(f"collecting episode {i} (seed {tasks[i].seed}) failed:\n{error}")
        episodes[i] = episode
        if progress is not None:
            progress(1)
    return episodes  # type: ignore[return-value]  # every slot filled: a failed episode raised above


def actor_mean(policy: Any, observations: Any) -> Any:
    """The mean action of an SB3 ``ActorCriticPolicy`` (what it plays deterministically, before the clip)."""
    features = policy.extract_features(observations, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def fit_actor(
    policy: Any,
    observations: np.ndarray,
    labels: np.ndarray,
    *,
    epochs: int,
    learning_rate: float,
    batch_size: int,
    rng: np.random.Generator,
) -> float:
    """Fit ``policy``'s actor (features, actor MLP, action layer; the value net and log std
    untouched) to ``labels`` by mean squared error, ``epochs`` passes in minibatches drawn
    from ``rng``. Returns the last pass's mean loss."""
    import torch

    params = [
        *policy.features_extractor.parameters(),
        *policy.mlp_extractor.policy_net.parameters(),
        *policy.action_net.parameters(),
    ]
    optimiser = torch.optim.Adam(params, lr=learning_rate)
    x, y = torch.from_numpy(np.ascontiguousarray(observations)), torch.from_numpy(np.ascontiguousarray(labels))
    loss_sum, batches = 0.0, 0
    policy.set_training_mode(True)
    for _ in range(epochs):
        order = rng.permutation(len(x))
        loss_sum, batches = 0.0, 0
        for start in range(0, len(order), batch_size):
            j = torch.from_numpy(order[start : start + batch_size])
            loss = ((actor_mean(policy, x[j]) - y[j]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            loss_sum, batches = loss_sum + loss.item(), batches + 1
    policy.set_training_mode(False)
    return loss_sum / max(batches, 1)
