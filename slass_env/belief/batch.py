"""Batched particle beliefs: the filters of N envs as arrays with a leading env axis.

:class:`BatchedParticleBelief` is THE implementation of the particle beliefs: the
single-env classes (:class:`~slass_env.belief.RBPF`, :class:`~slass_env.belief.TwoStageFilter`)
are views of env 0 of a batch of one (:class:`~slass_env.belief.base.ParticleBelief`).

Random numbers. Env n draws from its own generator ``rngs[n]`` exactly what a single
filter with that generator draws, in the same order: the source prior at construction
(or :meth:`reinit`), the control errors and then the source jitter at :meth:`predict`,
the resampling uniforms at :meth:`update`. Only those draws loop over the envs; the
arithmetic runs over the whole batch (compiled kernels, :mod:`slass_env.belief.kernels`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..model.bitgen import Generators
from ..model.checks import MAX_COORDINATE, check_array, check_seed
from ..model.config import SLASSConfig
from ..model.geometry import num_pairs, pair_indices
from . import kernels, recovery
from .health import COUNTS, FilterHealth, HealthTable
from .likelihood import RobustLikelihood, gate_ranges
from .resampling import effective_sample_size
from .stopping import stop_probability_xy


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """``rng`` itself if a Generator, else ``np.random.default_rng(rng)``."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (np.random.SeedSequence, np.random.BitGenerator)):
        return np.random.default_rng(rng)
    return np.random.default_rng(check_seed("rng (a numpy Generator or a seed)", rng))


class BatchedParticleBelief(ABC):
    """N envs' robot particles ``(N, M_r, K, 2)`` with log weights ``(N, M_r)``, and R source
    sets of S particles per env with log weights ``(N, R, S)``.

    Construction (section II) per env: every robot particle on that env's true starts
    (``robot_starts`` (K, 2) for all or (N, K, 2); default ``config.robot_starts``), source
    particles i.i.d. uniform over ``config.area``, uniform weights. :meth:`predict` is
    eq. (4)-(5) and the source jitter; :meth:`update` the outlier gate, the subclass's
    ``_weight`` (eq. 8-9, with the config's ``likelihood``: ``self.robust`` is ``None``
    for the paper's Gaussian one) and ``_resample``. Estimates are cached until the particles change.

    Subclasses keep the source particles in ``self._source`` in their kernels' layout and
    implement ``_source_sets``, ``_empty_store``, ``_init_source``, ``_source_blocks``,
    ``source_view``, ``_source_moment_inputs``, ``_set_robots``, ``_weight``, ``_resample``.
    """

    def __init__(
        self,
        config: SLASSConfig,
        rngs: Sequence[np.random.Generator | int | None],
        *,
        robot_starts: ArrayLike | None = None,
        gate_sigma: float = 8.0,
    ):
        if not isinstance(config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig, got {type(config).__name__}")
        if isinstance(gate_sigma, bool) or not isinstance(gate_sigma, (int, float, np.number)) or not gate_sigma > 0:
            raise ValueError(f"gate_sigma must be a number > 0, got {gate_sigma!r}")
        rngs = [as_rng(r) for r in rngs]
        if not rngs:
            raise ValueError("rngs: a batch needs at least one env (one generator each)")
        self.config = config
        self.range_model = config.range_model
        self.robust = RobustLikelihood.from_config(config)  # None: the paper's Gaussian eq. (1)
        self.gate_sigma = float(gate_sigma)
        self.num_envs = n = len(rngs)
        self.num_robots = k = config.num_robots
        self.num_robot_particles = m_r = config.num_robot_particles
        self._pairs = pair_indices(k)
        r, s = self._source_sets()
        self.num_source_particles = s
        self.rngs = Generators(rngs)
        #: the envs' records, views of the rows of ``health_table`` (counted with array operations)
        self.health_table = HealthTable(n)
        self.healths: list[FilterHealth] = self.health_table.records()
        self._robot_particles = np.empty((n, m_r, k, 2))
        self._source = self._empty_store(n, r, s)
        self.log_robot_weights = np.empty((n, m_r))
        self.log_source_weights = np.empty((n, r, s))
        self._lin_robot = np.empty((n, m_r))  # linear weights of the latest weight step, for resampling
        self._lin_source = np.empty((n, r, s))
        self._estimates: dict = {}
        self._work: dict = {}
        #: ``(source (E, K), pairs (E, P))`` masks of the ranges the next update may use, for
        #: the E envs it updates (``None``: all); the decentralised belief sets it.
        self.observed: tuple[np.ndarray, np.ndarray] | None = None
        starts = config.starts_array if robot_starts is None else robot_starts
        shape = (n, k, 2) if np.ndim(starts) == 3 else (k, 2)
        starts = np.broadcast_to(check_array("robot_starts", starts, shape), (n, k, 2))
        self.reinit(range(n), self.rngs, starts)

    # ----------------------------------------------------------------- layout (subclass)
    @abstractmethod
    def _source_sets(self) -> tuple[int, int]:
        """(R, S): the number of source sets per env and the particles per set."""

    @abstractmethod
    def _empty_store(self, n: int, r: int, s: int) -> np.ndarray:
        """An uninitialised source store for n envs."""

    @abstractmethod
    def _init_source(self, env: int) -> None:
        """Draw env's prior source particles (uniform over the area) from ``rngs[env]``."""

    @abstractmethod
    def _source_blocks(self) -> np.ndarray:
        """The store as (N, A, B, C), env n's block in the shape its jitter is drawn in (a view)."""

    @abstractmethod
    def source_view(self, env: int) -> np.ndarray:
        """Env's source particles as (R, S, 2) (a view of the store where possible)."""

    @abstractmethod
    def _source_moment_inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(sx, sy (N, R, S), log set weights (N, R), log_source_weights)`` for the estimate."""

    @abstractmethod
    def _set_robots(self) -> np.ndarray:
        """(N, R, K, 2): the robot positions each source set is conditioned on (a view or shared)."""

    @abstractmethod
    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """The weight step of one cycle for every env (gating included), without resampling."""

    @abstractmethod
    def _resample(self) -> None:
        """Resampling of both levels of every env, as the config's ``resample_threshold`` says."""

    # ----------------------------------------------------------------- episodes
    def reinit(
        self, envs: Sequence[int], rngs: Sequence[np.random.Generator], robot_starts: Sequence[ArrayLike] | np.ndarray
    ) -> None:
        """Start the listed envs afresh: generator ``rngs[j]`` and starts ``robot_starts[j]``
        for env ``envs[j]`` (the prior is drawn from it, as a new single filter would)."""
        m_r, (_, s) = self.num_robot_particles, self._source_sets()
        for j, n in enumerate(envs):
            self.rngs[n] = rngs[j]
            self.healths[n]._detach()  # the old record keeps its episode's numbers
            self.health_table.counts[n] = 0
            self.health_table.last_gated[n] = []
            self.healths[n] = FilterHealth._view(self.health_table, n)
            self._robot_particles[n] = robot_starts[j]
            self._init_source(n)
            self.log_robot_weights[n] = -np.log(m_r)
            self.log_source_weights[n] = -np.log(s)
            self._lin_robot[n] = 1.0 / m_r
            self._lin_source[n] = 1.0 / s
        self._estimates = {}

    # ----------------------------------------------------------------- filtering
    def predict(self, controls: ArrayLike, envs: Sequence[int] | None = None) -> None:
        """Propagate the envs' particles by the applied ``controls (N, K, 2)`` (eq. 4-5).

        Only ``envs`` (default: all) move; a zero control means the robot stood still (no
        control error); source particles get the jitter N(0, sigma_s^2 I).
        """
        c = check_array("controls", controls, (self.num_envs, self.num_robots, 2))
        if np.any(np.abs(c) > MAX_COORDINATE):
            raise ValueError(f"controls must be at most {MAX_COORDINATE:g} m per component")
        self._predict(c, envs)

    def _predict(
        self, c: np.ndarray, envs: Sequence[int] | np.ndarray | None = None, noise_scale: np.ndarray | None = None
    ) -> None:
        """``noise_scale (N, K)`` (default: 1 for a moving robot, 0 for a zero control)
        multiplies each robot's control-error standard deviation."""
        cfg = self.config
        self._estimates = {}
        moving = np.any(c != 0.0, axis=-1).astype(float) if noise_scale is None else np.asarray(noise_scale, float)
        sigma_c = float(np.sqrt(cfg.sigma_c2))
        sigma_s = float(np.sqrt(cfg.sigma_s2)) if cfg.sigma_s2 > 0 else 0.0
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs, dtype=np.intp)
        rp, blocks = self._robot_particles, self._source_blocks()
        kernels.predict_batch(self.rngs, envs, rp, c, moving, sigma_c, blocks, sigma_s)

    def update(
        self, source_ranges: ArrayLike, robot_ranges: ArrayLike | None = None, envs: Sequence[int] | None = None
    ) -> None:
        """Weight by one cycle's ranges (eq. 2, 8-9), normalise and resample.

        ``source_ranges (N, K)``, ``robot_ranges (N, K(K-1)/2)`` (may be omitted for K = 1),
        rows in env order. With ``envs``, only those envs are updated, from the rows
        ``source_ranges[j]`` for env ``envs[j]``.
        """
        n = self.num_envs if envs is None else len(envs)
        k, p = self.num_robots, num_pairs(self.num_robots)
        if robot_ranges is None and p == 0:
            robot_ranges = np.zeros((n, 0))
        z_src = check_array("source_ranges", source_ranges, (n, k), f" for {n} envs of {k} robots")
        z_rr = check_array("robot_ranges", robot_ranges, (n, p), f" for {n} envs of {k} robots")
        self._update(z_src, z_rr, envs)

    def _update(self, z_src: np.ndarray, z_rr: np.ndarray, envs: Sequence[int] | None = None) -> None:
        if envs is not None and len(envs) < self.num_envs:
            sub = self._subset(envs)
            sub.observed = self.observed
            sub._update(z_src, z_rr)
            self._put(envs, sub)
            return
        self._estimates = {}
        if self.config.source_recovery:
            self._recover(z_src, z_rr)
        self._weight(z_src, z_rr)
        self._estimates = {}
        self._resample()  # may leave the estimates of the resampled particles in the cache

    def _recover(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """The source recovery of ``SLASSConfig(source_recovery=True)``, before the weight step.

        Per env: the statistic d of the cycle's gated source ranges against the prior
        belief (:func:`~slass_env.belief.recovery.innovation_statistic`); after
        ``recovery_patience`` cycles in a row with d > ``recovery_threshold``, points drawn
        from ``rngs[n]`` where the ranges put the source
        (:func:`~slass_env.belief.recovery.range_posterior_points`) replace the
        ``round(recovery_fraction * S)`` lowest-weighted particles of every source set
        (:func:`~slass_env.belief.recovery.inject`). Nothing is drawn unless it fires.
        """
        cfg, model = self.config, self.range_model
        keep_src, _ = gate_ranges(z_src, z_rr, self._robot_particles, self._pairs, cfg.area, model, self.gate_sigma)
        if self.observed is not None:
            keep_src = keep_src & self.observed[0]
        r_mean, r_cov = self.robot_estimates()
        s_mean, s_cov = self.source_estimates()
        d = recovery.innovation_statistic(z_src, keep_src, r_mean, r_cov, s_mean, s_cov, model)
        sets, s = self._source_sets()
        count = max(1, min(s, round(cfg.recovery_fraction * s)))
        for n, h in enumerate(self.healths):
            h.recovery_streak = h.recovery_streak + 1 if d[n] > cfg.recovery_threshold else 0
            if h.recovery_streak < cfg.recovery_patience:
                continue
            h.recovery_streak = 0
            pts = recovery.range_posterior_points(
                self.rngs[n], z_src[n], keep_src[n], r_mean[n], r_cov[n], model, cfg.area, sets * count
            )
            if pts is not None:
                recovery.inject(self.source_view(n), self.log_source_weights[n], pts, count)
                h.recoveries += 1
        self._estimates = {}

    def _gate(self, z_src: np.ndarray, z_rr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The outlier gate of this cycle (:func:`~slass_env.belief.likelihood.gate_ranges`)."""
        self.health_table.clear_gated()
        cfg = self.config
        rp = self._robot_particles
        if self.observed is None:
            return gate_ranges(z_src, z_rr, rp, self._pairs, cfg.area, self.range_model, self.gate_sigma, self.healths)
        # ranges not received are neither used nor counted as gated
        obs_src, obs_rr = self.observed
        z_src, z_rr = np.where(obs_src, z_src, 0.0), np.where(obs_rr, z_rr, 0.0)
        keep_src, keep_rr = gate_ranges(z_src, z_rr, rp, self._pairs, cfg.area, self.range_model, self.gate_sigma)
        for n in np.flatnonzero(~((keep_src | ~obs_src).all(axis=1) & (keep_rr | ~obs_rr).all(axis=1))):
            self.healths[n].record_gated("source", keep_src[n] | ~obs_src[n])
            self.healths[n].record_gated("robot", keep_rr[n] | ~obs_rr[n])
        return keep_src & obs_src, keep_rr & obs_rr

    def _draw_uniforms(self, counts: np.ndarray, width: int) -> np.ndarray:
        """(N, width): row n holds the next ``counts[n]`` uniforms of env n's generator (0 after)."""
        u = np.zeros((self.num_envs, width))
        kernels.draw_uniforms(self.rngs, counts, u)
        return u

    def _uniforms(self, envs: np.ndarray) -> np.ndarray:
        """(N,) one uniform from each env of the mask ``envs`` (0 elsewhere)."""
        return self._draw_uniforms(envs.astype(np.intp), 1)[:, 0]

    def _row_uniforms(self, rows: np.ndarray) -> np.ndarray:
        """(N, R) one uniform per row of the mask ``rows``, drawn in row order from each env."""
        u = self._draw_uniforms(rows.sum(axis=1), rows.shape[1])
        if rows.all():
            return u
        out = np.zeros(rows.shape)
        for n in np.flatnonzero(rows.any(axis=1)):
            out[n, rows[n]] = u[n, : rows[n].sum()]
        return out

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_work": {}}  # work arrays are rebuilt on use

    # ----------------------------------------------------------------- work arrays
    def _scratch(self, name: str, shape: tuple) -> np.ndarray:
        """A work array of ``shape`` kept from cycle to cycle (no fresh pages every cycle)."""
        a = self._work.get(name)
        if a is None or a.shape != shape:
            a = self._work[name] = np.empty(shape)
        return a

    def _spare(self, name: str, like: np.ndarray) -> np.ndarray:
        """The other of two arrays shaped like ``like`` (a state array): the next cycle's state
        is written into it, then the two swap roles. A view of the state taken by a caller
        is therefore valid until the update after next; copy what you keep."""
        pool = self._work.setdefault(name, [])
        for a in pool:
            if a is not like and a.shape == like.shape and a.dtype == like.dtype:
                return a
        a = np.empty_like(like)
        pool[:] = [p for p in pool if p is like][:1] + [a]
        return a

    def _keep_old(self, reset: np.ndarray, log_w: np.ndarray, lin: np.ndarray, old: np.ndarray) -> None:
        """Put back the previous weights of the envs in ``reset`` (their update is skipped)."""
        for n in np.flatnonzero(reset):
            log_w[n] = old[n]
            lin[n] = np.exp(old[n])

    def _count_resets(self, reset: np.ndarray) -> None:
        self.health_table.counts[:, COUNTS.index("weight_resets")] += np.asarray(reset, dtype=bool)

    def _count_resamples(self, robot: np.ndarray, source: np.ndarray) -> None:
        """Add to each env's record: ``robot[n]`` robot-level and ``source[n]`` source-set resamplings."""
        counts = self.health_table.counts
        counts[:, COUNTS.index("robot_resamples")] += np.asarray(robot, dtype=np.int64)
        counts[:, COUNTS.index("source_resamples")] += np.asarray(source, dtype=np.int64)

    # ----------------------------------------------------------------- sub-batches
    def _subset(self, envs: Sequence[int]) -> BatchedParticleBelief:
        """A batch of the listed envs: copies of their arrays, their very generators and records."""
        envs = list(envs)
        sub = object.__new__(type(self))
        sub.__dict__.update(self.__dict__)
        sub.num_envs = len(envs)
        sub.rngs = Generators([self.rngs[n] for n in envs])
        sub.health_table = self.health_table.take(envs)
        sub.healths = sub.health_table.records()
        sub._work = {}
        for name in ("_robot_particles", "log_robot_weights", "log_source_weights", "_lin_robot", "_lin_source"):
            setattr(sub, name, getattr(self, name)[envs])
        sub._source = self._source[self._store_index(envs)]
        sub._estimates = {}
        return sub

    def _put(self, envs: Sequence[int], sub: BatchedParticleBelief) -> None:
        envs = list(envs)
        for name in ("_robot_particles", "log_robot_weights", "log_source_weights", "_lin_robot", "_lin_source"):
            getattr(self, name)[envs] = getattr(sub, name)
        self._source[self._store_index(envs)] = sub._source
        self.health_table.put(envs, sub.health_table)
        self._estimates = {}

    def _store_index(self, envs: list[int]):
        """The index of the listed envs in the source store (its env axis is the first by default)."""
        return envs

    # ----------------------------------------------------------------- estimates
    def _cached(self, key, compute):
        if key not in self._estimates:
            self._estimates[key] = compute()
        return self._estimates[key]

    def robot_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted means (N, K, 2) and covariances (N, K, 2, 2) of the robot positions (shared, do not modify)."""

        def compute():
            n, k = self.num_envs, self.num_robots
            mean, cov = np.empty((n, k, 2)), np.empty((n, k, 2, 2))
            kernels.robot_moments(self._robot_particles, self.log_robot_weights, mean, cov)
            return mean, cov

        return self._cached("robots", compute)

    def source_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted means (N, 2) and covariances (N, 2, 2) of the source position (shared, do not modify)."""

        def compute():
            mean, cov = np.empty((self.num_envs, 2)), np.empty((self.num_envs, 2, 2))
            kernels.moments(*self._source_moment_inputs(), mean, cov)
            return mean, cov

        return self._cached("source", compute)

    def stop_probabilities(self, radius: float | None = None) -> np.ndarray:
        """(N, K) the belief's probability that each robot is within ``radius`` (default
        ``config.stop_radius``) of the source (shared, do not modify)::

            P_k = sum_i w^(i) sum_j w^(i,j) [ ||x_k^(i) - x0^(i,j)|| <= radius ]

        over the source sets and the robot positions they are conditioned on (the RBPF:
        its robot particles; the two-stage belief: its stage-1 estimate), see
        :mod:`slass_env.belief.stopping`. ``SLASSConfig(stop_rule="belief")`` stops robot k
        when P_k >= ``stop_confidence``.
        """
        r = float(self.config.stop_radius if radius is None else radius)
        if not (np.isfinite(r) and r >= 0):
            raise ValueError(f"radius must be a finite distance >= 0 (m), got {radius!r}")

        def compute():
            sx, sy, log_set_w, log_ws = self._source_moment_inputs()
            robots = self._set_robots()
            w, ws = np.exp(log_set_w), np.exp(log_ws)
            return stop_probability_xy(robots[..., 0], robots[..., 1], w, sx, sy, ws, r)

        return self._cached(("stop", r), compute)

    def robot_ess(self) -> np.ndarray:
        """(N,) effective sample size of each env's robot level."""
        return effective_sample_size(np.exp(self.log_robot_weights))

    def source_ess(self) -> np.ndarray:
        """(N, R) effective sample size of each source set."""
        return effective_sample_size(np.exp(self.log_source_weights))
