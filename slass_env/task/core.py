"""The SLASS task: one episode of world + belief + rewards, shared by both environments.

The Gymnasium and PettingZoo environments are thin adapters over :class:`SLASSCore`, so
the same seed and the same actions give the same trajectory in both; :class:`SLASSCore`
is the one-env case of :class:`~slass_env.task.batched_core.BatchedCore`, which the
vector env runs for N envs.

One control cycle (Algorithm 1), as :meth:`SLASSCore.step` runs it:
    1. the directions become unit-norm controls (zero for stopped robots);
    2. the robots move with control error (eq. 3), the belief predicts (lines 6-8);
    3. the robots measure all ranges (eq. 2), the belief weights and resamples (lines 1-4);
    4. the stop rule (the truth's, or with ``stop_rule="belief"`` the belief's, after the
       update), the rewards and the episode end; rewards and success from the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..belief.base import Belief
from ..belief.decentralised import DecentralisedBelief
from ..belief.registry import belief_class, belief_view
from ..model.config import SLASSConfig
from ..model.scenario import Scenario
from ..model.world import World
from .batched_core import BatchedCore
from .observation import ObservationBuilder


@dataclass
class StepOutcome:
    team_reward: float
    robot_rewards: np.ndarray  # (K,) the individual rewards
    terminated: bool
    truncated: bool


class SLASSCore:
    """World, belief and task bookkeeping for one episode at a time.

    The core owns the episode's :class:`~slass_env.model.Scenario` (the config's fixed
    source, a random source drawn at reset, or the reset's per-episode options): envs and
    training code change the episode through :meth:`reset`'s ``options``, never by
    replacing the core.

    It is env 0 of a :class:`~slass_env.task.batched_core.BatchedCore` of one env
    (``self.batch``): ``world`` and ``belief`` are the single-env views of the batch's
    world and belief, so a single env and the batched env run the same code on the same
    random numbers. Its inputs (directions, reset options) are checked by the env
    adapters, once, before anything changes; the batch checks the episode's state.
    """

    def __init__(self, config: SLASSConfig):
        self.config = config
        self.belief_class = belief_class(config.belief)
        self.batch = BatchedCore(config, 1)
        self.obs_builder: ObservationBuilder = self.batch.obs_builder
        self.world: World = None  # type: ignore[assignment]  # set by reset()
        self.belief: Belief = None  # type: ignore[assignment]  # set by reset()
        self.scenario: Scenario = None  # type: ignore[assignment]  # set by reset()

    # ------------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator, options: dict | None = None) -> None:
        """Start an episode; every random stream is derived from one draw of ``rng``.

        The world's measurement noise, its control errors, the filter and the scenario
        (a random source) get independent child generators of ``SeedSequence(entropy)``,
        so the world's noise does not depend on how much randomness the filter (or the
        policy) consumes, nor on where the source is. ``options`` (``source_position``,
        ``robot_starts``, resolved by :func:`~slass_env.model.episode.check_options`) override
        the config's scenario for this episode only.
        """
        self.batch.reset([rng], [options])
        self.world = World.view(self.batch.world, 0)
        if self.config.decentralised:
            # the team's view: the Belief estimates, no central source_hypotheses
            self.belief = DecentralisedBelief(self.batch.belief, 0)  # type: ignore[assignment]
        else:
            self.belief = belief_view(self.config.belief, self.batch.belief, 0)
        self.scenario = self.world.scenario
        self.trails = [self.world.robot_positions.copy()]  # for rendering, bounded by max_cycles

    @property
    def done(self) -> bool:
        """The episode has ended (every robot stopped, or ``max_cycles`` reached)."""
        return self.world is not None and bool(self.batch.done[0])

    source_ranges = property(lambda self: self.batch.source_ranges[0], doc="(K,) latest source ranges")
    robot_ranges = property(lambda self: self.batch.robot_ranges[0], doc="(P,) latest robot pair ranges")
    violations_total = property(lambda self: int(self.batch.violations_total[0]), doc="pairs closer than d_min, summed")

    def step(self, directions: np.ndarray) -> StepOutcome:
        """One control cycle with the robots heading along ``directions (K, 2)`` (finite, as the
        adapter checked them)."""
        out = self.batch.step(np.asarray(directions, dtype=float)[None])
        self.trails.append(self.world.robot_positions.copy())
        team, robots = float(out.team_reward[0]), out.robot_rewards[0]
        return StepOutcome(team, robots, bool(out.terminated[0]), bool(out.truncated[0]))

    # ------------------------------------------------------------------ views
    def centralised_observation(self) -> np.ndarray:
        return self.batch.centralised_observations()[0]

    def agent_observations(self) -> list[np.ndarray]:
        return list(self.batch.agent_observations()[0])

    def info(self) -> dict:
        """Ground-truth metrics for evaluation (never used in the observations)."""
        return env_info(self.batch.infos(), 0)


#: The info keys of every env (``stop_probability`` too under ``stop_rule="belief"``), each a
#: numpy int64 or float64 scalar, a 0-d bool array (a flag) or a fixed-shape array on every
#: step, reset included.
INFO_KEYS = (
    "cycle", "distances", "source_error", "robot_errors", "min_separation", "separation_violations",
    "separation_violations_total", "stopped", "success", "is_success", "source_position",
    "filter_gated_ranges", "filter_weight_resets", "filter_robot_resamples", "filter_source_resamples",
    "filter_recoveries", "filter_recovery_streak", "filter_gated_source", "filter_gated_robot",
    "safety_adjusted", "safety_held", "safety_risk_proposed", "safety_risk", "safety_feasible",
)  # fmt: skip


def env_info(infos: dict, n: int) -> dict:
    """Env ``n``'s info dict from :meth:`BatchedCore.infos`, every value with a dtype (which
    TorchRL's info reader needs): numbers as ``np.int64`` / ``np.float64`` scalars, flags as
    0-d bool arrays (Gymnasium's ``SyncVectorEnv`` batches an ``np.bool_`` scalar into an
    object array, a 0-d array into a bool array), the rest as fresh arrays."""
    return {key: _entry(value, n) for key, value in infos.items() if key != "done"}


def _entry(value: np.ndarray, n: int) -> np.generic | np.ndarray:
    if value.ndim > 1:
        return value[n].copy()
    return np.array(value[n]) if value.dtype == np.bool_ else value[n]
