"""The ground truth: true robot and source positions, the stop rule, the measurements.

:class:`BatchedWorld` holds N envs' worlds as arrays with a leading env axis; :class:`World`
is one env of it (env 0 of a batch of one, or a view of env i of a batch).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np

from .bitgen import Generators
from .communication import heard_links
from .config import SLASSConfig
from .geometry import distances, num_pairs, pair_indices
from .motion import unit_controls
from .normals import normals_batch
from .scenario import Scenario


class BatchedWorld:
    """N simulated worlds of section II, each K robots and a stationary source.

    Arrays: ``robot_positions (N, K, 2)``, ``source_position (N, 2)``, ``stopped (N, K)``,
    ``cycle (N,)``. Env n has two generators, so that a seeded trial sees the same noise
    whatever the policy does (common random numbers): ``measurement_rngs[n]`` draws the
    range noise (eq. 1, K + K(K-1)/2 standard normals a cycle, source ranges first),
    ``motion_rngs[n]`` the control errors (eq. 3, 2K standard normals a cycle). Only those
    draws loop over the envs.

    NLOS faults (``config.nlos_probability`` p > 0, beyond the paper): each of the
    K + K(K-1)/2 ranges of a cycle is, independently with probability p, biased by
    +U(0, ``nlos_bias_max``). Env n draws them from ``nlos_rngs[n]``, 2 (K + K(K-1)/2)
    uniforms a cycle (whether each range is NLOS, then each bias, in range order, whatever
    p is), by default the first child of its measurement generator
    (``measurement_rngs[n].spawn(1)[0]``, made at reset): the eq. (1) noise is the same
    as with p = 0, and a range that is NLOS at p is NLOS at every larger p too. With
    p = 0 nothing is drawn and no generator is made: the paper's model, bit for bit.
    ``nlos_bias (N, K + K(K-1)/2)`` holds the latest cycle's biases (0 for a line-of-sight
    range), source ranges first.

    Stop rule (section IV): a robot within ``stop_radius`` of the source stops for good:
    its control is set to zero and it no longer moves, but it keeps measuring. With
    ``config.stop_rule="belief"`` the world does not apply it: the task core, which holds
    the belief, stops robots with :meth:`stop` (the robots do not know the truth), and
    ``stopped`` starts all False. Either way the episode's success is the truth's:
    :attr:`success` needs every robot stopped and within ``stop_radius`` of the source
    (under the true rule the second follows from the first: a stopped robot stays put).
    """

    def __init__(
        self,
        config: SLASSConfig,
        measurement_rngs: Sequence[np.random.Generator],
        motion_rngs: Sequence[np.random.Generator],
        scenarios: Sequence[Scenario | None],
        nlos_rngs: Sequence[np.random.Generator] | None = None,
    ):
        self.config = config
        self.range_model = config.range_model
        self.num_envs = n = len(scenarios)
        k = config.num_robots
        self._pairs = pair_indices(k)
        self.measurement_rngs = Generators(measurement_rngs)
        self.motion_rngs = Generators(motion_rngs)
        self.nlos_rngs: list[np.random.Generator | None] = [None] * n
        self.nlos_bias = np.zeros((n, k + num_pairs(k)))
        self.scenarios: list[Scenario] = [None] * n  # type: ignore[list-item]  # each set by reset_envs
        self.robot_positions = np.empty((n, k, 2))
        self.source_position = np.empty((n, 2))
        self.stopped = np.zeros((n, k), dtype=bool)
        self.cycle = np.zeros(n, dtype=np.int64)
        self.link_rngs: list[np.random.Generator | None] = [None] * n
        self.heard = np.ones((n, k, k), dtype=bool)
        self.reset_envs(range(n), self.measurement_rngs, self.motion_rngs, scenarios, nlos_rngs)

    def reset_envs(
        self,
        envs: Sequence[int],
        measurement_rngs: Sequence[np.random.Generator],
        motion_rngs: Sequence[np.random.Generator],
        scenarios: Sequence[Scenario | None],
        nlos_rngs: Sequence[np.random.Generator] | None = None,
    ) -> None:
        """Start the listed envs afresh: env ``envs[j]`` gets the j-th generators and scenario
        (``None``: the config's fixed starts and source). With NLOS faults, ``nlos_rngs[j]``
        (default: ``measurement_rngs[j].spawn(1)[0]``) draws them."""
        cfg = self.config
        envs = list(envs)
        for j, n in enumerate(envs):
            given = scenarios[j]
            sc = given if given is not None else Scenario(cfg.starts_array, cfg.source_array)
            self.scenarios[n] = sc
            self.measurement_rngs[n] = measurement_rngs[j]
            self.motion_rngs[n] = motion_rngs[j]
            if cfg.nlos_probability > 0:
                self.nlos_rngs[n] = measurement_rngs[j].spawn(1)[0] if nlos_rngs is None else nlos_rngs[j]
                self.nlos_bias[n] = 0.0
            if cfg.decentralised and cfg.message_dropout > 0:
                self.link_rngs[n] = motion_rngs[j].spawn(1)[0]
            self.robot_positions[n] = sc.robot_starts
            self.source_position[n] = sc.source_position
        self.cycle[envs] = 0
        if cfg.stop_rule == "true":
            self.stopped[envs] = self.distances_to_source()[envs] <= cfg.stop_radius
        else:
            self.stopped[envs] = False
        self._links(envs)

    def _links(self, envs: Sequence[int] | None) -> None:
        """This cycle's message links (decentralised only, :func:`~slass_env.model.communication.heard_links`):
        true distances within ``communication_radius``, losses drawn from ``link_rngs[n]``
        (a child of the motion generator, made at reset only when ``message_dropout > 0``:
        K x K uniforms a cycle)."""
        cfg = self.config
        if not cfg.decentralised:
            return
        order = list(range(self.num_envs)) if envs is None else list(envs)
        idx = np.asarray(order, dtype=np.intp)
        k = cfg.num_robots
        u = None
        if cfg.message_dropout > 0:
            u = np.empty((len(order), k, k))
            for j, n in enumerate(order):
                cast(np.random.Generator, self.link_rngs[n]).random(out=u[j])
        self.heard[idx] = heard_links(self.robot_positions[idx], cfg.communication_radius, cfg.message_dropout, u)

    def controls_from_directions(self, directions: np.ndarray) -> np.ndarray:
        """Unit-norm controls (times ``step_length``) along ``directions (N, K, 2)``; zero for stopped robots."""
        c = unit_controls(directions, self.config.step_length)
        c[self.stopped] = 0.0
        return c

    def move(self, controls: np.ndarray, envs: Sequence[int] | None = None) -> None:
        """Apply ``controls (N, K, 2)`` with control error (eq. 3) to ``envs`` (default all), then the true
        stop rule (``config.stop_rule="true"``; with ``"belief"`` the task core calls :meth:`stop`).

        x_n = x_{n-1} + c + n, n ~ N(0, sigma_c^2 I) (:func:`~slass_env.model.motion.motion_step`),
        no error for a zero control (a stopped robot stays put).
        """
        cfg = self.config
        order = range(self.num_envs) if envs is None else envs
        idx = slice(None) if envs is None else np.asarray(envs, dtype=np.intp)
        controls = np.where(self.stopped[idx, :, None], 0.0, controls[idx])
        noise = self._normals("motion", order, controls.shape)
        noise *= np.sqrt(cfg.sigma_c2)
        noise *= np.any(controls != 0.0, axis=-1)[..., None]
        self.robot_positions[idx] = self.robot_positions[idx] + controls + noise
        if cfg.stop_rule == "true":
            self.stopped[idx] |= self.distances_to_source()[idx] <= cfg.stop_radius
        self.cycle[idx] += 1
        self._links(envs)

    def stop(self, robots: np.ndarray) -> None:
        """Stop the robots of the ``(N, K)`` bool mask for good (``stop_rule="belief"``: the
        task core decides from the belief); robots already stopped stay stopped."""
        self.stopped |= np.asarray(robots, dtype=bool)

    def measure(self, envs: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The K source ranges and K(K-1)/2 robot ranges of this cycle (eq. 1-2) of ``envs`` (default all).

        Returns ``(source_ranges (n, K), robot_ranges (n, K(K-1)/2))``, one row per listed
        env; each env draws its source ranges first, then the pair ranges
        (:func:`~slass_env.model.range_model.measure`). With NLOS faults the biases are
        added after (:meth:`_nlos_biases`).
        """
        order = range(self.num_envs) if envs is None else envs
        idx = slice(None) if envs is None else np.asarray(envs, dtype=np.intp)
        k, p = self.config.num_robots, num_pairs(self.config.num_robots)
        noise = self._normals("measurement", order, (len(order), k + p))
        r = np.concatenate([self.distances_to_source()[idx], self.pair_distances()[idx]], axis=1)
        mean, var = self.range_model.mean_variance(r)
        z = mean + np.sqrt(var) * noise
        if self.config.nlos_probability > 0:
            z += self._nlos_biases(order, idx)
        return z[:, :k], z[:, k:]

    def _normals(self, stream: str, order: Sequence[int], shape: tuple) -> np.ndarray:
        """``shape`` standard normals, row j from the ``stream`` ("motion", "measurement")
        generator of env ``order[j]``: ``rng.standard_normal(shape[1:])``'s numbers, from
        :func:`~slass_env.model.normals.normals_batch` in one call for many envs."""
        rngs = self.motion_rngs if stream == "motion" else self.measurement_rngs
        out = np.empty(shape)
        normals_batch(rngs, order, out)
        return out

    def _nlos_biases(self, order: Sequence[int], idx) -> np.ndarray:
        """(n, K + P) this cycle's NLOS biases of the listed envs (also kept in ``nlos_bias``):
        per env, K + P uniforms u (NLOS when u < p), then K + P uniforms v (bias b v)."""
        cfg = self.config
        u = np.empty((len(order), 2, self.nlos_bias.shape[1]))
        for j, n in enumerate(order):
            cast(np.random.Generator, self.nlos_rngs[n]).random(out=u[j])
        bias = np.where(u[:, 0] < cfg.nlos_probability, cfg.nlos_bias_max * u[:, 1], 0.0)
        self.nlos_bias[idx] = bias
        return bias

    # ------------------------------------------------------------ ground-truth metrics
    def distances_to_source(self) -> np.ndarray:
        """(N, K) true distances of the robots to the source."""
        return distances(self.robot_positions, self.source_position[:, None, :])

    def pair_distances(self) -> np.ndarray:
        """(N, P) true distances between the robot pairs."""
        k1, k2 = self._pairs
        return distances(self.robot_positions[:, k1], self.robot_positions[:, k2])

    def pair_close(self) -> np.ndarray:
        """(N, P) bool: pairs closer than d_min now."""
        return self.pair_distances() < self.config.d_min

    def close_pairs_per_robot(self) -> np.ndarray:
        """(N, K) the number of pairs closer than d_min each robot is part of."""
        close = self.pair_close().astype(float)
        out = np.zeros(self.stopped.shape)
        for p, (k1, k2) in enumerate(zip(*self._pairs)):
            out[:, k1] += close[:, p]
            out[:, k2] += close[:, p]
        return out

    def min_separation(self) -> np.ndarray:
        """(N,) smallest distance between two robots (inf for a single robot)."""
        d = self.pair_distances()
        return d.min(axis=1) if d.shape[1] else np.full(self.num_envs, np.inf)

    def separation_violations(self) -> np.ndarray:
        """(N,) number of robot pairs closer than d_min now."""
        return self.pair_close().sum(axis=1)

    def within_radius(self) -> np.ndarray:
        """(N, K) bool: the robot is truly within ``stop_radius`` of the source now."""
        return self.distances_to_source() <= self.config.stop_radius

    @property
    def all_stopped(self) -> np.ndarray:
        """(N,) every robot of the env has stopped: the episode ends (terminated)."""
        return self.stopped.all(axis=1)  # type: ignore[return-value]  # numpy's stubs: a 2-D array's all(axis=1) is an array

    @property
    def success(self) -> np.ndarray:
        """(N,) every robot of the env has stopped, truly within the stop radius (a robot
        that the belief rule stopped outside it is a failure)."""
        return self.all_stopped & self.within_radius().all(axis=1)


class World:
    """The simulated world of section II: K robots and a stationary source (one env).

    Two generators drive it, so that a seeded trial sees the same noise whatever the
    policy does (common random numbers): ``measurement_rng`` draws the range noise
    (eq. 1, K + K(K-1)/2 standard normals a cycle, source ranges first), ``motion_rng``
    the control errors (eq. 3, 2K standard normals a cycle); with NLOS faults
    (``config.nlos_probability > 0``) ``nlos_rng`` (default: ``measurement_rng.spawn(1)[0]``)
    draws them (see :class:`BatchedWorld`).

    ``scenario`` gives the starts and the source; ``None`` takes the config's fixed ones.

    Stop rule (section IV): a robot within ``stop_radius`` of the source stops for good:
    its control is set to zero and it no longer moves, but it keeps measuring; with
    ``config.stop_rule="belief"`` the task core stops robots from the belief instead
    (see :class:`BatchedWorld`). :attr:`success` is the truth's under either rule.

    This is env 0 of a :class:`BatchedWorld` of one env (:meth:`view` shows env i of any
    batch): the very code, and random numbers, of the batched env.
    """

    def __init__(
        self,
        config: SLASSConfig,
        measurement_rng: np.random.Generator,
        motion_rng: np.random.Generator,
        scenario: Scenario | None = None,
        nlos_rng: np.random.Generator | None = None,
    ) -> None:
        nlos = None if nlos_rng is None else [nlos_rng]
        self._bind(BatchedWorld(config, [measurement_rng], [motion_rng], [scenario], nlos), 0)

    @classmethod
    def view(cls, batch: BatchedWorld, index: int = 0) -> World:
        """Env ``index`` of ``batch`` (no copy: it follows the batch)."""
        self = cls.__new__(cls)
        self._bind(batch, index)
        return self

    def _bind(self, batch: BatchedWorld, index: int) -> None:
        self._batch, self._i = batch, int(index)
        self.config = batch.config
        self.range_model = batch.range_model

    def _row(name: str, doc: str):  # type: ignore[misc]  # a property factory, used in the class body only
        def get(self):
            return getattr(self._batch, name)[self._i]

        def set_(self, value):
            getattr(self._batch, name)[self._i] = value

        return property(get, set_, doc=doc)

    robot_positions = _row("robot_positions", "(K, 2) true robot positions (a view of the batch's row)")
    source_position = _row("source_position", "(2,) true source position")
    stopped = _row("stopped", "(K,) robots that have stopped (for good)")
    del _row

    cycle = property(lambda self: int(self._batch.cycle[self._i]), doc="control cycles since the start")
    scenario = property(lambda self: self._batch.scenarios[self._i], doc="the episode's Scenario")
    measurement_rng = property(lambda self: self._batch.measurement_rngs[self._i], doc="range-noise generator")
    motion_rng = property(lambda self: self._batch.motion_rngs[self._i], doc="control-error generator")
    nlos_rng = property(lambda self: self._batch.nlos_rngs[self._i], doc="NLOS generator (None without NLOS)")
    nlos_bias = property(lambda self: self._batch.nlos_bias[self._i], doc="(K + P,) the latest NLOS biases")
    heard = property(lambda self: self._batch.heard[self._i], doc="(K, K) this cycle's message links (decentralised)")

    def controls_from_directions(self, directions: np.ndarray) -> np.ndarray:
        """Unit-norm controls (times ``step_length``) along ``directions (K, 2)``; zero for stopped robots."""
        c = unit_controls(directions, self.config.step_length)
        c[self.stopped] = 0.0
        return c

    def move(self, controls: np.ndarray) -> None:
        """Apply ``controls (K, 2)`` with control error (eq. 3), then the stop rule."""
        full = np.zeros(self._batch.robot_positions.shape)
        full[self._i] = controls
        self._batch.move(full, [self._i])

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """The K source ranges and K(K-1)/2 robot ranges of this cycle (eq. 1-2)."""
        z_src, z_rr = self._batch.measure([self._i])
        return z_src[0], z_rr[0]

    # ------------------------------------------------------------ ground-truth metrics
    def distances_to_source(self) -> np.ndarray:
        return distances(self.robot_positions, self.source_position[None, :])

    def pair_distances(self) -> np.ndarray:
        k1, k2 = self._batch._pairs
        return distances(self.robot_positions[k1], self.robot_positions[k2])

    def pair_close(self) -> np.ndarray:
        """(P,) bool: pairs closer than d_min now."""
        return self.pair_distances() < self.config.d_min

    def close_pairs_per_robot(self) -> np.ndarray:
        """(K,) the number of pairs closer than d_min each robot is part of."""
        return self._batch.close_pairs_per_robot()[self._i]

    def min_separation(self) -> float:
        """Smallest distance between two robots (inf for a single robot)."""
        return float(self._batch.min_separation()[self._i])

    def separation_violations(self) -> int:
        """Number of robot pairs closer than d_min now."""
        return int(np.sum(self.pair_close()))

    @property
    def all_stopped(self) -> bool:
        """Every robot has stopped: the episode ends (terminated)."""
        return bool(self.stopped.all())

    @property
    def success(self) -> bool:
        """Every robot has stopped, truly within the stop radius."""
        return self.all_stopped and bool(np.all(self.distances_to_source() <= self.config.stop_radius))
