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

from .config import SLASSConfig
from .filter_common import check_controls
from .observation import ObservationBuilder
from .rbpf import RBPF
from .two_stage import TwoStageFilter
from .world import World


def make_belief(config: SLASSConfig, rng: np.random.Generator):
    """The belief chosen by ``config.estimator``."""
    cls = RBPF if config.estimator == "rbpf" else TwoStageFilter
    return cls(config, rng)


@dataclass
class StepOutcome:
    team_reward: float
    robot_rewards: np.ndarray  # (K,) the individual rewards
    terminated: bool
    truncated: bool


class SLASSCore:
    """World, belief and task bookkeeping for one episode at a time."""

    def __init__(self, config: SLASSConfig):
        self.config = config
        self.obs_builder = ObservationBuilder(config)
        self.world: World | None = None
        self.belief = None

    # ------------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode; every random stream is derived from one draw of ``rng``.

        The world's measurement noise, its control errors and the filter get independent
        child generators of ``SeedSequence(entropy)``, so the world's noise does not depend
        on how much randomness the filter (or the policy) consumes.
        """
        entropy = int(rng.integers(0, 2**63 - 1))
        meas_ss, motion_ss, filter_ss = np.random.SeedSequence(entropy).spawn(3)
        cfg = self.config
        self.world = World(cfg, np.random.default_rng(meas_ss), np.random.default_rng(motion_ss))
        self.belief = make_belief(cfg, np.random.default_rng(filter_ss))
        self.trails = [self.world.robot_positions.copy()]
        self.violations_total = 0
        self.source_ranges, self.robot_ranges = self.world.measure()
        self.belief.update(self.source_ranges, self.robot_ranges)
        self._distances = self.world.distances_to_source()

    def step(self, directions: np.ndarray) -> StepOutcome:
        """One control cycle with the robots heading along ``directions (K, 2)``."""
        cfg, world = self.config, self.world
        directions = check_controls(directions, cfg.num_robots)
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
        pairs_close = world.pair_distances() < cfg.d_min
        violations = int(pairs_close.sum())
        self.violations_total += violations
        terminated = world.success
        truncated = (not terminated) and world.cycle >= cfg.max_cycles

        team = (cfg.reward_progress * float(np.mean(progress))
                + (cfg.reward_success if terminated else 0.0)
                - cfg.reward_separation * violations
                - cfg.reward_time)
        per_robot_close = np.zeros(cfg.num_robots)
        np.add.at(per_robot_close, world._pairs[0], pairs_close)
        np.add.at(per_robot_close, world._pairs[1], pairs_close)
        individual = (cfg.reward_progress * progress + cfg.reward_success * just_stopped
                      - cfg.reward_separation * per_robot_close - cfg.reward_time)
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
        w, _cfg = self.world, self.config
        s_mean, _ = self.belief.source_estimate()
        r_mean, _ = self.belief.robot_estimate()
        return {
            "cycle": int(w.cycle),
            "distances": w.distances_to_source(),
            "source_error": float(np.linalg.norm(s_mean - w.source_position)),
            "robot_errors": np.linalg.norm(r_mean - w.robot_positions, axis=1),
            "min_separation": w.min_separation(),
            "separation_violations": w.separation_violations(),
            "separation_violations_total": int(self.violations_total),
            "stopped": w.stopped.copy(),
            "success": w.success,
            "filter": self.belief.health.as_dict(),
        }
