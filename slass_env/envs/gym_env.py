"""Gymnasium adapter: one centralised controller for all K robots (``SLASS-v0``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from ..model.checks import check_array, check_seed
from ..model.config import SLASSConfig
from ..model.episode import check_options
from .adapter import CoreAdapter


class SLASSEnv(CoreAdapter, gym.Env):
    """## Description

    K robots without GNSS localise themselves and a stationary RF source from range
    measurements alone (Xu, Zhang, Chen, "RF-Based Simultaneous Localization and Source
    Seeking for Multi-Robot Systems"), and must reach the source. One agent controls all
    robots. The robots' positions and the source are tracked by a belief (the paper's
    Rao-Blackwellised particle filter, or the two-stage benchmark filter); the observation
    is a summary of that belief and of the latest ranges, never the ground truth.

    ## Action space

    ``Box(-1, 1, (2K,), float32)``: a direction ``(dx_k, dy_k)`` per robot, flattened
    robot by robot. Robot k moves ``step_length`` (1 m) along it, as the paper's
    ||c|| = 1, with control error N(0, sigma_c^2 I); a direction of norm below 1e-8 means
    stay (no move, no error). Stopped robots do not move whatever the action. NaN, inf or
    wrong-shape actions raise ``ValueError`` and change nothing.

    ## Observation space

    ``Box(low, high, (7K + 3 + K(K-1)/2 + 1 + K,), float32)``, from the belief only.
    Lengths are normalised by L = half the larger side of the area (75 m), positions are
    relative to the area's centre, ranges are divided by the area's diagonal D (212 m);
    every entry is clipped into its bounds.

    | entries          | size     | bounds   | meaning                                             |
    |------------------|----------|----------|-----------------------------------------------------|
    | robot_estimates  | 2K       | [-2, 2]  | estimated (x, y) of each robot, (x - centre) / L    |
    | robot_std        | 2K       | [0, 1]   | std of each robot estimate along x and y, / L       |
    | source_relative  | 2K       | [-3, 3]  | source estimate minus each robot's estimate, / L    |
    | source_cov       | 3        | [-1, 1]  | source estimate (std_x / L, std_y / L, correlation) |
    | source_ranges    | K        | [-1, 2]  | latest measured source -> robot ranges, / D         |
    | robot_ranges     | K(K-1)/2 | [-1, 2]  | latest measured pair ranges (0,1), (0,2), ..., / D  |
    | stopped          | K        | [0, 1]   | 1 if the robot has stopped (by the stop rule)       |
    | time_left        | 1        | [0, 1]   | remaining cycles / max_cycles                       |

    (``env.unwrapped.observation_table()`` prints the same table with exact indices.)

    ## Rewards

    A team reward per cycle, from the ground truth:
    ``reward_progress * mean_k(d_k(n-1) - d_k(n))`` (the mean decrease of the distances to
    the source, in m) ``+ reward_success`` on the cycle the episode succeeds (every robot
    stopped, truly within ``stop_radius``)
    ``- reward_separation * #pairs closer than d_min - reward_time``
    ``+ reward_estimate * (e(n-1) - e(n))``, e the distance of the belief's source estimate
    from the true source (a shaping term for training). Defaults 1, 10, 0, 0, 0:
    separations below ``d_min`` are counted in ``info`` and are not penalised unless
    ``reward_separation > 0``.

    ## Starting state

    Robots at ``robot_starts`` (paper: (0,0), (5,0), (0,5)), the source at
    ``source_position`` (paper: (100, 100)); with ``source_position="random"`` the source
    is drawn at every reset from the reset seed, uniform over ``area`` and at least
    ``source_min_distance`` (20 m) from every start. ``reset(options={"source_position":
    (x, y), "robot_starts": [...]})`` overrides either for one episode (validated like the
    config; the next reset without options is back to the config's scenario). The belief
    starts with every robot particle on the true starts and the source particles uniform
    on the area, and is updated with the first cycle's ranges before the first
    observation.

    ## Episode end

    A robot stops for good (its control is zero, it keeps measuring) by the config's
    ``stop_rule``:

    * ``"true"`` (default, the paper's rule): when its true distance to the source is at
      most ``stop_radius`` (5 m, the paper's, up to K = 6; larger for
      larger teams: :func:`slass_env.model.scenario.default_stop_radius`);
    * ``"belief"``: when the belief says it is within ``stop_radius`` with probability at
      least ``stop_confidence`` (0.9), P_k = sum_i w^(i) sum_j w^(i,j)
      [||x_k^(i) - x0^(i,j)|| <= stop_radius] over the belief's robot and source particles
      (``env.unwrapped.belief.stop_probability()``), evaluated after each cycle's filter
      update (not the reset's), so the robot stands still from the next cycle.

    Terminated when every robot has stopped. Success (``info["success"]``,
    ``is_success``, the ``reward_success`` bonus) is the truth's under either rule: every
    robot stopped and truly within ``stop_radius`` of the source. Under the true rule
    termination is success; under the belief rule a robot stopped outside the radius (a
    false stop) cannot move again, so the episode terminates, once every robot has
    stopped, as a failure (``success`` False).

    Truncated after ``max_cycles`` (500) cycles, by the env itself: ``gym.make`` adds no
    ``TimeLimit`` (``max_episode_steps`` is not set), so ``gym.make("SLASS-v0",
    max_cycles=800)`` runs 800 cycles and ``time_left`` reaches 0 on the last one.
    Stepping an ended episode raises ``RuntimeError``: call ``reset()``.

    ## Info

    The same keys on every step, reset included, every value with a dtype and a fixed
    shape, so a tensor library (TorchRL, RLlib) can stack them: numbers are ``np.int64`` /
    ``np.float64`` scalars, flags 0-d bool arrays (``bool(info["success"])``; Gymnasium's
    ``SyncVectorEnv`` would batch an ``np.bool_`` scalar into an object array), the rest
    arrays. Ground truth for evaluation, never in the observation:

    | key                           | type       | meaning                                                 |
    |-------------------------------|------------|---------------------------------------------------------|
    | cycle                         | int        | control cycles run in this episode                      |
    | distances                     | (K,) float | true distance of each robot to the source (m)           |
    | source_error                  | float      | distance of the belief's source estimate from the truth |
    | robot_errors                  | (K,) float | distance of each robot's estimate from its true position|
    | min_separation                | float      | smallest true pair distance (m; inf for K = 1)          |
    | separation_violations         | int        | pairs truly closer than ``d_min`` this cycle            |
    | separation_violations_total   | int        | the same, summed over the episode                       |
    | stopped                       | (K,) bool  | robots stopped by the stop rule                         |
    | success                       | bool       | every robot stopped truly within ``stop_radius``        |
    | is_success                    | bool       | = ``success``: False until the episode succeeds (SB3)   |
    | source_position               | (2,) float | the true source                                         |
    | filter_gated_ranges           | int        | ranges the filter dropped as outliers, in all           |
    | filter_weight_resets          | int        | updates whose weights all vanished (update skipped)     |
    | filter_robot_resamples        | int        | robot-level resampling events                           |
    | filter_source_resamples       | int        | source rows resampled                                   |
    | filter_recoveries             | int        | source re-injections (``source_recovery=True``)         |
    | filter_recovery_streak        | int        | cycles in a row the source ranges went unexplained      |
    | filter_gated_source           | (K,) bool  | robots whose source range was gated on this update      |
    | filter_gated_robot            | (K,) int   | per robot, its pair ranges gated on this update         |
    | stop_probability              | (K,) float | ``stop_rule="belief"`` only: each robot's P_k           |

    The filter's counters are cumulative over the episode. The full record, with the names
    of the gated ranges (``"source[k]"``, ``"robot[p]"``, a list whose length varies: not
    tensor-friendly), is ``env.unwrapped.belief.health`` (``.as_dict()``). The unwrapped
    env exposes ``true_robot_positions`` (K, 2), ``true_source_position`` (2,) (read-only
    copies) and ``belief`` for evaluation and scripted policies.

    ## Arguments

    Every :class:`slass_env.SLASSConfig` field is a keyword argument (an unknown one raises
    ``TypeError``: "got an unexpected keyword argument ..."; a bad value ``ValueError``) (``num_robots``,
    ``d_min``, ``num_robot_particles``, ``num_source_particles``, ``belief``,
    ``source_position``, the reward weights, ...), or pass ``config=SLASSConfig(...)``;
    plus ``render_mode`` in ``{None, "rgb_array", "human"}``. A dict as the one positional
    argument is taken as the fields (RLlib builds an env class as ``cls(env_config)``)::

        env = gym.make("SLASS-v0", num_robots=3, belief="two_stage", source_position="random")

    ## Version history

    * v0 (0.3.0): infos a tensor library can stack: the same keys on every step,
      ``is_success`` on every step, the filter's record as ``filter_*`` entries (the nested
      ``info["filter"]`` dict is gone); an unknown keyword argument raises ``TypeError``
      (:class:`slass_env.model.UnknownFieldError`, also a ``ValueError``).

    * v0 (0.2.0): ``stop_rule="belief"`` (``stop_confidence``, ``info["stop_probability"]``);
      ``estimator`` renamed ``belief``; random sources and reset options;
      ``is_success``; the time limit follows ``max_cycles``; stepping an ended episode raises;
      the default ``stop_radius`` grows with K for teams of more than 6 robots;
      ``decentralised=True`` (one belief per robot; the observation is then the team's view:
      each robot's estimate of itself and the mixture of their source estimates);
      ``reward_estimate`` (the decrease of the source estimate's true error).
    * v0 (0.1.0): first release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self, render_mode: str | Mapping | None = None, config: SLASSConfig | None = None, **config_fields: Any
    ) -> None:
        self._setup(render_mode, config, config_fields)
        k = self.config.num_robots
        low, high = self.core.obs_builder.global_bounds
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2 * k,), dtype=np.float32)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        options = check_options(self.config, options, warn=True)  # a bad option changes nothing, not even the generator
        super().reset(seed=check_seed("seed", seed))  # a numpy integer as an int: Gymnasium's seeding wants one
        self.core.reset(self.np_random, options)
        if self.render_mode == "human":
            self.render()
        return self.core.centralised_observation(), self.core.info()

    def step(self, action: ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict]:
        directions = self._check_action(action)
        out = self.core.step(directions)
        if self.render_mode == "human":
            self.render()
        return self.core.centralised_observation(), out.team_reward, out.terminated, out.truncated, self.core.info()

    def _check_action(self, action: ArrayLike) -> np.ndarray:
        k = self.config.num_robots
        a = check_array("action", action, (2 * k,), " (a direction per robot, flattened)")
        return a.reshape(k, 2)

    def render(self) -> np.ndarray | None:
        if self._renderer is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        return self._draw()

    def observation_table(self) -> str:
        return self.core.obs_builder.table(self.core.obs_builder.global_blocks)

    @property
    def unwrapped(self) -> SLASSEnv:
        """The env itself (as ``gym.Env.unwrapped``), typed as a :class:`SLASSEnv`."""
        return self
