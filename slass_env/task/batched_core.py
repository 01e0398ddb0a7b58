"""The SLASS task for N envs at once: batched world + batched belief + rewards.

:class:`BatchedCore` is THE implementation of the task; :class:`~slass_env.task.core.SLASSCore`
(both single envs run on it) is the case N = 1. One control cycle (Algorithm 1):
    1. the directions become unit-norm controls (zero for stopped robots); with
       ``separation="chance"`` the safety filter (:mod:`slass_env.task.safety`) makes them
       meet the separation chance constraint on the belief, whatever policy proposed them;
    2. the robots move with control error (eq. 3), the belief predicts (lines 6-8);
    3. the robots measure all ranges (eq. 2), the belief weights and resamples (lines 1-4);
    4. the stop rule (the truth's, applied by the world in step 2, or with
       ``stop_rule="belief"`` the belief's, applied here after the update: a moving robot
       stops for good when P_k >= ``stop_confidence``), the rewards and the episode end;
       rewards and success are evaluated on the ground truth.
Envs that are (auto)reset within a step skip 1-2 and start a new episode instead; every
env's update of step 3 then runs in one batched update (their stop rule waits for their
first cycle).

Random numbers: env n's episode draws one integer from that env's generator at its reset,
``SeedSequence(entropy).spawn(4)`` gives the world's measurement noise, its control
errors, the filter and the scenario their own child streams: exactly the single env's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..belief.decentralised import BatchedDecentralisedRBPF
from ..belief.health import COUNTS as HEALTH_COUNTS
from ..belief.health import gated_flags
from ..belief.registry import batched_belief_class
from ..model.config import SLASSConfig
from ..model.episode import draw_scenario
from ..model.geometry import pair_indices
from ..model.world import BatchedWorld
from .observation import ObservationBuilder
from .safety import SafetyFilter

#: The safety filter's info entries (:class:`~slass_env.task.safety.SafetyReport`'s fields) and their dtypes.
SAFETY_INFO = {
    "safety_adjusted": np.int64,
    "safety_held": np.int64,
    "safety_risk_proposed": np.float64,
    "safety_risk": np.float64,
    "safety_feasible": np.bool_,
}


@dataclass
class BatchedOutcome:
    """One batched step: ``team_reward (N,)``, ``robot_rewards (N, K)``, ``terminated``,
    ``truncated (N,)`` (zeros and False for the envs that were reset in the step)."""

    team_reward: np.ndarray
    robot_rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


class BatchedCore:
    """Worlds, beliefs and task bookkeeping of N envs, one episode at a time each.

    Arrays with a leading env axis: ``source_ranges (N, K)``, ``robot_ranges (N, P)`` (the
    latest readings), ``violations_total (N,)``, and with ``stop_rule="belief"``
    ``stop_probability (N, K)`` (P_k after the latest update, ``None`` under the true rule);
    ``world`` (:class:`BatchedWorld`) and ``belief`` (the config's batched belief) hold the
    rest.

    Its inputs are checked once, by the env adapters, before anything changes: the
    directions (finite, (N, K, 2)) and the reset options (resolved by
    :func:`slass_env.model.episode.check_env_options`); the core checks only its own
    state (reset first, no step of an ended episode).

    Episode end and success: an env terminates when every robot has stopped; it succeeds
    when, in addition, every robot is truly within ``stop_radius`` (the same under the
    true rule; under the belief rule a robot stopped outside the radius ends the episode,
    once all have stopped, as a failure: ``success`` False, no ``reward_success``).
    """

    def __init__(self, config: SLASSConfig, num_envs: int):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = config
        self.num_envs = int(num_envs)
        self.belief_class = BatchedDecentralisedRBPF if config.decentralised else batched_belief_class(config.belief)
        self.obs_builder = ObservationBuilder(config)
        self.world: BatchedWorld = None  # type: ignore[assignment]  # set by reset()
        # the batched belief (BatchedParticleBelief, LoopedBatch or BatchedDecentralisedRBPF: one
        # duck-typed interface), set by reset()
        self.belief: Any = None
        self.stop_probability: np.ndarray | None = None
        self._belief_stop = config.stop_rule == "belief"
        self._source_errors: np.ndarray | None = None  # with reward_estimate: e(n) of each env
        self.safety_filter = (
            SafetyFilter(
                config.d_min, config.step_length, config.separation_risk, config.sigma_c2, config.separation_margin
            )
            if config.separation == "chance"
            else None
        )
        self.safety: dict[str, np.ndarray] = {key: np.zeros(self.num_envs, dtype=dt) for key, dt in SAFETY_INFO.items()}

    # ------------------------------------------------------------------ episodes
    def _episode_streams(self, rngs: Sequence[np.random.Generator], options: Sequence[dict | None]):
        """Per env: (measurement rng, motion rng, filter rng, scenario), from one draw of its ``rngs[j]``."""
        out = []
        for rng, opts in zip(rngs, options):
            entropy = int(rng.integers(0, 2**63 - 1))
            meas_ss, motion_ss, filter_ss, scenario_ss = np.random.SeedSequence(entropy).spawn(4)
            scenario = draw_scenario(self.config, np.random.default_rng(scenario_ss), opts)
            gens = [np.random.default_rng(ss) for ss in (meas_ss, motion_ss, filter_ss)]
            out.append((*gens, scenario))
        return [list(x) for x in zip(*out)]

    def reset(self, rngs: Sequence[np.random.Generator], options: Sequence[dict | None] | None = None) -> None:
        """Start an episode in every env; env n's streams come from one draw of ``rngs[n]``.

        ``options[n]`` (``source_position``, ``robot_starts``) override the config's scenario
        for env n's episode (resolved by :func:`~slass_env.model.episode.check_env_options`).
        """
        n = self.num_envs
        options = [None] * n if options is None else list(options)
        if len(rngs) != n or len(options) != n:
            raise ValueError(f"reset needs {n} generators and {n} options, got {len(rngs)} and {len(options)}")
        meas, motion, filt, scenarios = self._episode_streams(rngs, options)
        self.world = BatchedWorld(self.config, meas, motion, scenarios)
        starts = np.stack([s.robot_starts for s in scenarios])
        self.belief = self.belief_class(self.config, filt, robot_starts=starts)
        if self.config.decentralised:  # the messages of the cycle: the world's links, the robots' stopped flags
            self.belief.heard, self.belief.stopped = self.world.heard, self.world.stopped
        self.violations_total = np.zeros(n, dtype=np.int64)
        self._clear_safety(range(n))
        self.source_ranges, self.robot_ranges = self.world.measure()
        self.belief._update(self.source_ranges, self.robot_ranges)
        self._distances = self.world.distances_to_source()
        self._source_errors = self._estimate_errors() if self.config.reward_estimate else None
        if self._belief_stop:
            self.stop_probability = self.belief.stop_probabilities(self.config.stop_radius).copy()

    def reset_envs(
        self,
        envs: Sequence[int],
        rngs: Sequence[np.random.Generator],
        options: Sequence[dict | None] | None = None,
    ) -> None:
        """Start a new episode in the listed envs only (the others are left as they are)."""
        envs = list(envs)
        options = [None] * len(envs) if options is None else list(options)
        self._start(envs, rngs, options)
        z_src, z_rr = self.world.measure(envs)
        self.source_ranges[envs], self.robot_ranges[envs] = z_src, z_rr
        self.belief._update(z_src, z_rr, envs)
        self._distances[envs] = self.world.distances_to_source()[envs]
        if self._source_errors is not None:
            self._source_errors[envs] = self._estimate_errors()[envs]
        if self._belief_stop:
            assert self.stop_probability is not None  # set by reset() under the belief rule
            self.stop_probability[envs] = self.belief.stop_probabilities(self.config.stop_radius)[envs]

    def _start(self, envs: list[int], rngs, options) -> None:
        """New episodes' worlds and beliefs in ``envs`` (no measurement yet)."""
        meas, motion, filt, scenarios = self._episode_streams(rngs, options)
        self.world.reset_envs(envs, meas, motion, scenarios)
        self.belief.reinit(envs, filt, [s.robot_starts for s in scenarios])
        self.violations_total[envs] = 0
        self._clear_safety(envs)

    def _clear_safety(self, envs) -> None:
        """The safety entries of a new episode: nothing changed, no risk, feasible."""
        envs = list(envs)
        for key, value in self.safety.items():
            value[envs] = key == "safety_feasible"

    @property
    def done(self) -> np.ndarray:
        """(N,) the env's episode has ended (every robot stopped, or ``max_cycles`` reached)."""
        w = self.world
        if w is None:
            return np.zeros(self.num_envs, dtype=bool)
        return w.all_stopped | (w.cycle >= self.config.max_cycles)

    # ------------------------------------------------------------------ one cycle
    def step(
        self,
        directions: np.ndarray,
        reset: Sequence[int] = (),
        rngs: Sequence[np.random.Generator] = (),
        options: Sequence[dict | None] | None = None,
    ) -> BatchedOutcome:
        """One control cycle of every env, the robots heading along ``directions (N, K, 2)``
        (finite, checked by the caller); the envs in ``reset`` start a new episode instead
        (``rngs[j]``, ``options[j]`` for env ``reset[j]``; their directions are ignored)."""
        cfg, world = self.config, self.world
        if world is None:
            raise RuntimeError("call reset() before step()")
        reset = list(reset)
        options = [None] * len(reset) if options is None else list(options)
        stepping = np.ones(self.num_envs, dtype=bool)
        stepping[reset] = False
        ended = np.flatnonzero(self.done & stepping)
        if ended.size:
            which = f" (env {int(ended[0])})" if self.num_envs > 1 else ""
            raise RuntimeError(f"the episode is over{which} (terminated or truncated): call reset()")
        moving = None if not reset else [int(i) for i in np.flatnonzero(stepping)]
        was_stopped = world.stopped.copy()
        if reset:
            self._start(reset, rngs, options)
        controls = world.controls_from_directions(directions)
        if self.safety_filter is not None:
            controls = self._filter_controls(controls, stepping)
        world.move(controls, moving)
        self.belief._predict(controls, moving)
        self.source_ranges, self.robot_ranges = self.world.measure()
        self.belief._update(self.source_ranges, self.robot_ranges)
        if self._belief_stop:
            self._stop_from_belief(stepping)

        d_prev, d = self._distances, world.distances_to_source()
        self._distances = d
        progress = d_prev - d
        just_stopped = world.stopped & ~was_stopped
        within = d <= cfg.stop_radius  # under the true rule every robot that stopped is within
        violations = world.separation_violations()
        terminated = world.all_stopped & stepping
        truncated = ~terminated & stepping & (world.cycle >= cfg.max_cycles)
        team = (
            cfg.reward_progress * np.mean(progress, axis=1)
            + np.where(terminated & within.all(axis=1), cfg.reward_success, 0.0)
            - cfg.reward_separation * violations
            - cfg.reward_time
        )
        individual = (
            cfg.reward_progress * progress
            + cfg.reward_success * (just_stopped & within)
            - cfg.reward_separation * world.close_pairs_per_robot()
            - cfg.reward_time
        )
        if self._source_errors is not None:  # reward_estimate: the belief's source error went down (m)
            e_prev, e = self._source_errors, self._estimate_errors()
            self._source_errors = e
            gain = cfg.reward_estimate * (e_prev - e)
            team += gain
            individual += gain[:, None]
        self.violations_total += np.where(stepping, violations, 0)
        team[~stepping] = 0.0
        individual[~stepping] = 0.0
        return BatchedOutcome(team, individual, terminated, truncated)

    def _filter_controls(self, controls: np.ndarray, stepping: np.ndarray) -> np.ndarray:
        """``separation="chance"``: the stepping envs' controls through the safety filter, on
        each env's robot belief (decentralised: each robot's own); the reports into
        :attr:`safety`. The one place every policy's decision passes through."""
        safety = self.safety_filter
        assert safety is not None  # called only with separation="chance"
        out = controls.copy()
        stopped = self.world.stopped
        for n in map(int, np.flatnonzero(stepping)):
            if self.config.decentralised:
                b, k = self.belief, self.config.num_robots
                rows = slice(n * k, (n + 1) * k)
                particles = b.inner._robot_particles[rows]
                weights = _weights(b.inner.log_robot_weights[rows])
                out[n], report = safety.filter_own(
                    particles, weights, controls[n], stopped[n], b.heard[n], b.known_stopped[n]
                )
            else:
                particles, weights = self._robot_cloud(n)
                out[n], report = safety.filter(particles, weights, controls[n], stopped[n])
            for key, value in zip(SAFETY_INFO, (report.adjusted, report.held, report.risk_proposed, report.risk,
                                                report.feasible)):  # fmt: skip
                self.safety[key][n] = value
        return out

    def _robot_cloud(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Env ``n``'s joint robot particles (M, K, 2) and normalised weights (M,)."""
        b = self.belief
        if hasattr(b, "_robot_particles"):
            return b._robot_particles[n], _weights(b.log_robot_weights[n])
        one = b.beliefs[n]  # a looped third-party belief
        w = np.asarray(one.robot_weights, dtype=float)
        return np.asarray(one.robot_particles, dtype=float), w / w.sum()

    def _estimate_errors(self) -> np.ndarray:
        """(N,) distance of the belief's source estimate from the true source (m): ``info["source_error"]``, and
        e(n) of ``reward_estimate``."""
        return np.linalg.norm(self.belief.source_estimates()[0] - self.world.source_position, axis=-1)

    def _stop_from_belief(self, stepping: np.ndarray) -> None:
        """``stop_rule="belief"``: after the cycle's update, stop for good the moving robots of
        the stepping envs whose P_k >= ``stop_confidence`` (they stand still from the next cycle)."""
        p = self.belief.stop_probabilities(self.config.stop_radius).copy()
        self.stop_probability = p
        self.world.stop((p >= self.config.stop_confidence) & stepping[:, None])

    # ------------------------------------------------------------------ views
    def estimates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(robot means (N, K, 2), robot covs, source means (N, 2), source covs) of the beliefs."""
        return (*self.belief.robot_estimates(), *self.belief.source_estimates())

    def centralised_observations(self) -> np.ndarray:
        """(N, D) the centralised observations (``SLASS-v0``'s), from the beliefs."""
        w = self.world
        return self.obs_builder.centralised_batch(
            self.estimates(), self.source_ranges, self.robot_ranges, w.stopped, w.cycle
        )

    def agent_observations(self) -> np.ndarray:
        """(N, K, D_agent) the per-robot observations (the PettingZoo env's), from the beliefs.

        Decentralised: robot k's from its own filter and the stopped flags it knows (a
        robot's observation holds only its own ranges)."""
        w = self.world
        z_src, z_rr = self.source_ranges, self.robot_ranges
        if not self.config.decentralised:
            return self.obs_builder.per_agent_batch(self.estimates(), z_src, z_rr, w.stopped, w.cycle)
        n, k = self.num_envs, self.config.num_robots
        own = np.arange(k)
        stopped = self.belief.known_stopped.copy()
        stopped[:, own, own] = w.stopped
        rep = [np.repeat(a, k, axis=0) for a in (z_src, z_rr, w.cycle)]
        obs = self.obs_builder.per_agent_batch(
            self.belief.robot_own_estimates(), rep[0], rep[1], stopped.reshape(n * k, k), rep[2]
        )
        return obs.reshape(n, k, k, -1)[:, own, own]

    def infos(self) -> dict:
        """Ground-truth metrics of every env as arrays with a leading env axis (never observed).

        Keys as the single env's ``info`` (:data:`INFO_KEYS`, every value a fixed-shape
        number array), and with ``stop_rule="belief"`` ``stop_probability`` (N, K); ``done``
        marks the envs whose episode has ended.
        """
        w = self.world
        r_mean = self.belief.robot_estimates()[0]
        table = getattr(self.belief, "health_table", None)  # the records as arrays, or one record per env
        if table is not None:
            counts, gated_lists = table.counts.copy(), table.last_gated
        else:
            healths = self.belief.healths
            counts = np.array([[getattr(h, key) for key in HEALTH_COUNTS] for h in healths], dtype=np.int64)
            gated_lists = [h.last_gated for h in healths]
        k = self.config.num_robots
        gated_source = np.zeros((self.num_envs, k), dtype=bool)
        gated_robot = np.zeros((self.num_envs, k), dtype=np.int64)
        for n, gated in enumerate(gated_lists):
            if gated:  # rare: an outlier range was dropped on the latest update
                gated_source[n], gated_robot[n] = gated_flags(gated, pair_indices(k), k)
        success = w.success
        out = {
            "cycle": w.cycle.copy(),
            "distances": w.distances_to_source(),
            "source_error": self._estimate_errors(),
            "robot_errors": np.linalg.norm(r_mean - w.robot_positions, axis=-1),
            "min_separation": w.min_separation(),
            "separation_violations": w.separation_violations(),
            "separation_violations_total": self.violations_total.copy(),
            "stopped": w.stopped.copy(),
            "success": success,
            "is_success": success.copy(),
            "source_position": w.source_position.copy(),
            **{f"filter_{key}": counts[:, j] for j, key in enumerate(HEALTH_COUNTS)},
            "filter_gated_source": gated_source,
            "filter_gated_robot": gated_robot,
            **{key: value.copy() for key, value in self.safety.items()},
            "done": self.done,
        }
        if self.stop_probability is not None:
            out["stop_probability"] = self.stop_probability.copy()
        return out


def _weights(log_w: np.ndarray) -> np.ndarray:
    """Normalised weights from log weights (rows of ``log_w``)."""
    w = np.exp(log_w - np.max(log_w, axis=-1, keepdims=True))
    return w / w.sum(axis=-1, keepdims=True)
