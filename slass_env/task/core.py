"""The SLASS task: one episode of world + belief + rewards, shared by both environments.

The Gymnasium and PettingZoo environments are thin adapters over :class:`SLASSCore`, so
the same seed and the same actions give the same trajectory in both.

One control cycle (Algorithm 1), as :meth:`SLASSCore.step` runs it:
    1. the directions become unit-norm controls (zero for stopped robots);
    2. the robots move with control error (eq. 3), the belief predicts (lines 6-8);
    3. the robots measure all ranges (eq. 2), the belief weights and resamples (lines 1-4);
    4. the stop rule, the rewards and the episode end are evaluated on the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..belief.base import Belief
from ..belief.registry import belief_class
from ..model.checks import check_array
from ..model.config import SLASSConfig
from ..model.scenario import Scenario, check_options, draw_scenario
from ..model.world import World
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
    """

    def __init__(self, config: SLASSConfig):
        self.config = config
        self.belief_class = belief_class(config.belief)
        self.obs_builder = ObservationBuilder(config)
        self.world: World | None = None
        self.belief: Belief | None = None
        self.scenario: Scenario | None = None

    # ------------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator, options: dict | None = None) -> None:
        """Start an episode; every random stream is derived from one draw of ``rng``.

        The world's measurement noise, its control errors, the filter and the scenario
        (a random source) get independent child generators of ``SeedSequence(entropy)``,
        so the world's noise does not depend on how much randomness the filter (or the
        policy) consumes, nor on where the source is. ``options`` (``source_position``,
        ``robot_starts``) override the config's scenario for this episode only; they are
        validated before anything changes.
        """
        check_options(self.config, options)  # refuse bad options before any state changes
        entropy = int(rng.integers(0, 2**63 - 1))
        meas_ss, motion_ss, filter_ss, scenario_ss = np.random.SeedSequence(entropy).spawn(4)
        cfg = self.config
        scenario = draw_scenario(cfg, np.random.default_rng(scenario_ss), options)
        self.scenario = scenario
        self.world = World(cfg, np.random.default_rng(meas_ss), np.random.default_rng(motion_ss), scenario)
        self.belief = self.belief_class(cfg, np.random.default_rng(filter_ss), robot_starts=scenario.robot_starts)
        self.trails = [self.world.robot_positions.copy()]  # for rendering, bounded by max_cycles
        self.violations_total = 0
        self.source_ranges, self.robot_ranges = self.world.measure()
        self.belief.update(self.source_ranges, self.robot_ranges)
        self._distances = self.world.distances_to_source()

    def check_options(self, options: dict | None) -> None:
        """``ValueError`` naming the bad reset option, before anything is changed."""
        check_options(self.config, options)

    @property
    def done(self) -> bool:
        """The episode has ended (success, or ``max_cycles`` reached)."""
        w = self.world
        return w is not None and (w.success or w.cycle >= self.config.max_cycles)

    def step(self, directions: np.ndarray) -> StepOutcome:
        """One control cycle with the robots heading along ``directions (K, 2)``."""
        cfg, world = self.config, self.world
        if world is None:
            raise RuntimeError("call reset() before step()")
        if self.done:
            raise RuntimeError("the episode is over (terminated or truncated): call reset()")
        directions = check_array("directions", directions, (cfg.num_robots, 2))
        was_stopped = world.stopped.copy()
        controls = world.controls_from_directions(directions)
        world.move(controls)
        self.belief.predict(controls)
        self.source_ranges, self.robot_ranges = world.measure()
        self.belief.update(self.source_ranges, self.robot_ranges)
        self.trails.append(world.robot_positions.copy())

        d_prev, d = self._distances, world.distances_to_source()
        self._distances = d
        progress = d_prev - d
        just_stopped = world.stopped & ~was_stopped
        violations = world.separation_violations()
        self.violations_total += violations
        terminated = world.success
        truncated = (not terminated) and world.cycle >= cfg.max_cycles

        team = (
            cfg.reward_progress * float(np.mean(progress))
            + (cfg.reward_success if terminated else 0.0)
            - cfg.reward_separation * violations
            - cfg.reward_time
        )
        individual = (
            cfg.reward_progress * progress
            + cfg.reward_success * just_stopped
            - cfg.reward_separation * world.close_pairs_per_robot()
            - cfg.reward_time
        )
        return StepOutcome(float(team), individual, bool(terminated), bool(truncated))

    # ------------------------------------------------------------------ views
    def centralised_observation(self) -> np.ndarray:
        w = self.world
        return self.obs_builder.centralised(self.belief, self.source_ranges, self.robot_ranges, w.stopped, w.cycle)

    def agent_observations(self) -> list[np.ndarray]:
        w = self.world
        return self.obs_builder.per_agent(self.belief, self.source_ranges, self.robot_ranges, w.stopped, w.cycle)

    def info(self) -> dict:
        """Ground-truth metrics for evaluation (never used in the observations)."""
        w = self.world
        s_mean, _ = self.belief.source_estimate()
        r_mean, _ = self.belief.robot_estimate()
        info = {
            "cycle": int(w.cycle),
            "distances": w.distances_to_source(),
            "source_error": float(np.linalg.norm(s_mean - w.source_position)),
            "robot_errors": np.linalg.norm(r_mean - w.robot_positions, axis=1),
            "min_separation": w.min_separation(),
            "separation_violations": w.separation_violations(),
            "separation_violations_total": int(self.violations_total),
            "stopped": w.stopped.copy(),
            "success": w.success,
            "source_position": w.source_position.copy(),
            "filter": self.belief.health.as_dict(),
        }
        if self.done:
            info["is_success"] = bool(w.success)  # what SB3's Monitor / EvalCallback read
        return info
