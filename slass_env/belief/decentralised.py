"""Decentralised SLASS (beyond the paper): every robot its own RBPF, fed by local messages.

The paper's future work. With ``SLASSConfig(decentralised=True)`` robot k of every env
keeps its own Rao-Blackwellised particle filter (eq. 6-9) over all K robot positions and
the source, with the config's particle counts. The N envs x K robots filters are one
:class:`~slass_env.belief.rbpf.BatchedRBPF` of N K rows (row ``n K + k``: robot k of env
n), so they run on the same kernels as the central filter.

**Messages.** Each cycle, after moving and measuring, robot j broadcasts one message:
its id, the control it applied, its stopped flag, its source range, its K - 1 ranges to
the others and its estimate of its own position (mean and covariance)
(:data:`MEASUREMENT_BYTES` + 4 (K - 1) bytes in float32). Robot k receives it
when the world's link says so (``World.heard``: within ``communication_radius``, not lost
with probability ``message_dropout``; :mod:`slass_env.model.communication`). Raw ranges
rather than a belief summary: a filter weighted with the ranges it has is still an exact
Bayes update (no double counting when the same information reaches a robot twice, no
fusion rule to approximate), and a message is O(K) numbers, not O(particles).

**Robot k's update.** Prediction (eq. 4-5): robot j's hypotheses move by the control j
announced when k heard j's message this cycle (its own always), with the motion model's
error; otherwise by the last control k heard from j, with a control error whose standard
deviation is widened to :func:`unheard_sigma` (a heading k does not know), unless k knows
j has stopped. When k hears j and knows j much worse than j knows itself (after a gap in
the links: k's spread of j above twice j's own plus 0.5 m), k redraws its hypotheses of j
from j's own estimate (:meth:`BatchedDecentralisedRBPF._adopt_self_estimates`): without
this, hypotheses of j that drifted tens of metres while out of range made the pair ranges
pull k's own estimate away when the link came back.

Weighting (eq. 8-9): the ranges k received (its own source range and its ranges to the
robots it heard, plus the ranges of every robot it heard); the others count as not
measured (:attr:`~slass_env.belief.batch.BatchedParticleBelief.observed`); a pair range
is used only when robot k heard both its ends (:func:`received_masks`).

**The team's view** (the Gymnasium observation and the metrics): robot k's position is
robot k's own estimate of itself; the source estimate is the moment-matched mixture of the
K robots' source estimates.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..model.config import SLASSConfig
from ..model.geometry import pair_indices
from .base import readonly
from .health import COUNTS, FilterHealth, HealthTable
from .rbpf import RBPF, BatchedRBPF

#: Bytes of a measurement message besides the pair ranges: id (2), control (2 x 4),
#: stopped flag (1), source range (4), the sender's estimate of itself (mean 2 x 4,
#: covariance 3 x 4).
MEASUREMENT_BYTES = 35

#: Robot k adopts robot j's estimate of itself when its own spread of j exceeds this many
#: times j's own, plus :data:`ADOPT_SLACK` (m).
ADOPT_RATIO, ADOPT_SLACK = 2.0, 0.5

#: Bytes of a decision message (the coordination round of the decentralised controller): id and control.
DECISION_BYTES = 10


def bytes_per_robot_cycle(num_robots: int) -> int:
    """Bytes one robot broadcasts per cycle: a measurement message and a decision message."""
    return MEASUREMENT_BYTES + 4 * (num_robots - 1) + DECISION_BYTES


def unheard_sigma(config: SLASSConfig) -> float:
    """Control-error std (m per axis) for a robot whose control was not heard: the model's
    sigma_c plus a unit step in an unknown direction, sqrt(sigma_c^2 + step^2 / 2)."""
    return float(np.sqrt(config.sigma_c2 + 0.5 * config.step_length**2))


def received_masks(heard: np.ndarray, pairs: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The ranges each robot's filter may use, from the links ``heard (N, K, K)``.

    Returns ``source (N, K, K)``: ``[n, k, j]`` robot k has robot j's source range;
    ``pairs (N, K, P)``: robot k uses the range of pair (a, b) when it heard both a and b
    this cycle (itself included). A range to a robot not heard is measured but not used:
    k's hypotheses of that robot have spread (its control is unknown), and weighting by
    a range to a badly known robot pulls k's own estimate off (K = 2, 30 m radius: k's
    own error grew to 26 m when it used them).
    """
    k1, k2 = pairs
    return heard.copy(), heard[:, :, k1] & heard[:, :, k2]


class BatchedDecentralisedRBPF:
    """N envs x K robots' own RBPFs, with the batched-belief interface the task core uses.

    ``rngs`` are the N envs' filter generators; robot k of env n draws from the k-th of
    ``rngs[n].spawn(K)``. Before each ``_predict``/``_update`` the core sets
    :attr:`heard` (the world's links of the cycle).
    """

    def __init__(
        self, config: SLASSConfig, rngs: Sequence[np.random.Generator], *, robot_starts: ArrayLike | None = None
    ):
        if not config.decentralised:
            raise ValueError("BatchedDecentralisedRBPF needs a config with decentralised=True")
        self.config = config
        self.num_envs = n = len(rngs)
        self.num_robots = k = config.num_robots
        self._pairs = pair_indices(k)
        starts = config.starts_array if robot_starts is None else np.asarray(robot_starts, dtype=float)
        starts = np.broadcast_to(starts, (n, k, 2))
        inner_rngs = [g for rng in rngs for g in rng.spawn(k)]
        self.inner = BatchedRBPF(config, inner_rngs, robot_starts=np.repeat(starts, k, axis=0))
        self.heard = np.ones((n, k, k), dtype=bool)  # the core shares the world's links and stopped flags
        self.stopped = np.zeros((n, k), dtype=bool)
        self.known_controls = np.zeros((n, k, k, 2))  # [n, k, j]: the last control robot k heard from j
        self.known_stopped = np.zeros((n, k, k), dtype=bool)  # [n, k, j]: k knows j has stopped
        self.received = np.zeros((n, k), dtype=np.int64)  # messages received (others'), per robot
        self.adoptions = np.zeros((n, k), dtype=np.int64)  # hypotheses of another robot redrawn from its message
        self.cycles = np.zeros(n, dtype=np.int64)
        self._unheard_scale = unheard_sigma(config) / np.sqrt(config.sigma_c2) if config.sigma_c2 > 0 else 0.0

    # ------------------------------------------------------------------ rows
    def rows(self, envs: Sequence[int] | np.ndarray | None) -> np.ndarray:
        """The inner rows of the listed envs (all by default), env-major."""
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs, dtype=np.intp)
        return (envs[:, None] * self.num_robots + np.arange(self.num_robots)[None, :]).reshape(-1)

    def robot_view(self, env: int, robot: int) -> RBPF:
        """Robot ``robot``'s own filter in env ``env``, as a single-env (read-only) :class:`RBPF`."""
        return RBPF.view(self.inner, env * self.num_robots + robot, readonly=True)

    @property
    def health_table(self) -> HealthTable:
        """Per env, the robots' filter records summed (``recovery_streak``: the longest;
        ``last_gated``: robot 0's), derived from the inner filters' table."""
        n, k = self.num_envs, self.num_robots
        inner = self.inner.health_table
        per_robot = inner.counts.reshape(n, k, -1)
        table = HealthTable(n)
        table.counts = per_robot.sum(axis=1)
        streak = COUNTS.index("recovery_streak")
        table.counts[:, streak] = per_robot[:, :, streak].max(axis=1)
        table.last_gated = [list(inner.last_gated[e * k]) for e in range(n)]
        return table

    @property
    def healths(self) -> list[FilterHealth]:
        """Per env, a view of :attr:`health_table` (a snapshot: the filters count in theirs)."""
        return self.health_table.records()

    # ------------------------------------------------------------------ episodes
    def reinit(
        self, envs: Sequence[int], rngs: Sequence[np.random.Generator], robot_starts: Sequence[ArrayLike]
    ) -> None:
        k = self.num_robots
        inner_rngs = [g for rng in rngs for g in rng.spawn(k)]
        starts = [s for s in robot_starts for _ in range(k)]
        self.inner.reinit(list(self.rows(envs)), inner_rngs, starts)
        envs = list(envs)
        self.known_controls[envs] = 0.0
        self.known_stopped[envs] = False
        self.received[envs] = 0
        self.adoptions[envs] = 0
        self.cycles[envs] = 0

    # ------------------------------------------------------------------ one cycle
    def _predict(self, c: np.ndarray, envs: Sequence[int] | None = None) -> None:
        """Robot k's filter predicts with the controls it knows (see the module doc).

        ``c (N, K, 2)`` are the applied controls; :attr:`stopped` ``(N, K)`` the robots'
        stopped flags after the move (what their messages say).
        """
        n, k = self.num_envs, self.num_robots
        heard = self.heard
        if envs is not None:  # an env starting a new episode this cycle hears nothing (its controls are ignored)
            mask = np.zeros(n, dtype=bool)
            mask[list(envs)] = True
            heard = heard & mask[:, None, None]
        applied = np.broadcast_to(c[:, None, :, :], (n, k, k, 2))
        self.known_controls = np.where(heard[..., None], applied, self.known_controls)
        # a robot heard moved by the control it announced, even when that move stopped it
        # (its stopped flag is the one after the move); one not heard stands still if k knew it had stopped
        unheard = np.where(self.known_stopped[..., None], 0.0, self.known_controls)
        controls = np.where(heard[..., None], applied, unheard)
        self.known_stopped |= heard & self.stopped[:, None, :]
        moving = np.any(controls != 0.0, axis=-1)
        scale = np.where(heard, moving.astype(float), np.where(self.known_stopped, 0.0, self._unheard_scale))
        rows = None if envs is None else self.rows(envs)
        self.inner._predict(controls.reshape(n * k, k, 2), rows, scale.reshape(n * k, k))
        self._adopt_self_estimates(envs)

    def _adopt_self_estimates(self, envs: Sequence[int] | None) -> None:
        """Robot k redraws its hypotheses of a robot j it hears when j knows itself much
        better than k does: std (RMS over the axes) of k's estimate of j above
        ``ADOPT_RATIO`` times j's own plus ``ADOPT_SLACK`` m. The draws are
        N(j's mean, j's covariance) (what j's message carries), from k's generator."""
        n, k = self.num_envs, self.num_robots
        mean, cov = self.inner.robot_estimates()
        mean, cov = mean.reshape(n, k, k, 2), cov.reshape(n, k, k, 2, 2)
        own = np.arange(k)
        self_mean, self_cov = mean[:, own, own], cov[:, own, own]  # (N, K, 2), (N, K, 2, 2): j of itself
        spread = np.sqrt(np.trace(cov, axis1=-2, axis2=-1) / 2)  # (N, K, K): k of j
        self_spread = np.sqrt(np.trace(self_cov, axis1=-2, axis2=-1) / 2)  # (N, K)
        adopt = self.heard & (spread > ADOPT_RATIO * self_spread[:, None, :] + ADOPT_SLACK)
        adopt[:, own, own] = False
        if envs is not None:
            mask = np.zeros(n, dtype=bool)
            mask[list(envs)] = True
            adopt &= mask[:, None, None]
        if not adopt.any():
            return
        m_r = self.inner.num_robot_particles
        for e, kk, j in zip(*np.nonzero(adopt)):
            row = e * k + kk
            chol = np.linalg.cholesky(self_cov[e, j] + 1e-9 * np.eye(2))
            z = self.inner.rngs[row].standard_normal((m_r, 2))
            self.inner._robot_particles[row, :, j] = self_mean[e, j] + z @ chol.T
            self.adoptions[e, kk] += 1
        self.inner._estimates = {}

    def _update(self, z_src: np.ndarray, z_rr: np.ndarray, envs: Sequence[int] | None = None) -> None:
        """Each robot's filter weights by the ranges it received (rows of ``envs``, default all)."""
        k = self.num_robots
        idx = np.arange(self.num_envs) if envs is None else np.asarray(envs, dtype=np.intp)
        heard = self.heard[idx]
        obs_src, obs_rr = received_masks(heard, self._pairs)
        self.received[idx] += heard.sum(axis=2) - 1
        self.cycles[idx] += 1
        self.inner.observed = (obs_src.reshape(-1, k), obs_rr.reshape(len(idx) * k, -1))
        try:
            self.inner._update(
                np.repeat(z_src, k, axis=0), np.repeat(z_rr, k, axis=0), None if envs is None else list(self.rows(envs))
            )
        finally:
            self.inner.observed = None

    # ------------------------------------------------------------------ the team's view
    def robot_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, K, 2), (N, K, 2, 2): robot k's own estimate of itself, per env."""
        mean, cov = self.inner.robot_estimates()
        n, k = self.num_envs, self.num_robots
        mean, cov = mean.reshape(n, k, k, 2), cov.reshape(n, k, k, 2, 2)
        own = np.arange(k)
        return mean[:, own, own], cov[:, own, own]

    def source_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2), (N, 2, 2): the equal-weight mixture of the robots' source estimates."""
        mean, cov = self.inner.source_estimates()
        n, k = self.num_envs, self.num_robots
        mean, cov = mean.reshape(n, k, 2), cov.reshape(n, k, 2, 2)
        m = mean.mean(axis=1)
        d = mean - m[:, None, :]
        return m, cov.mean(axis=1) + np.einsum("nki,nkj->nij", d, d) / k

    def stop_probabilities(self, radius: float | None = None) -> np.ndarray:
        """(N, K): robot k's own belief that it is within ``radius`` of the source
        (:meth:`~slass_env.belief.batch.BatchedParticleBelief.stop_probabilities` of its filter):
        with ``stop_rule="belief"`` each robot decides its stop on its own belief."""
        p = self.inner.stop_probabilities(radius)
        n, k = self.num_envs, self.num_robots
        own = np.arange(k)
        return p.reshape(n, k, k)[:, own, own]

    def robot_own_estimates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each robot's full estimates, as ``(N K, K, 2)``, ``(N K, K, 2, 2)``, ``(N K, 2)``,
        ``(N K, 2, 2)`` (row ``n K + k``: robot k of env n): the per-agent observations' input."""
        return (*self.inner.robot_estimates(), *self.inner.source_estimates())


class DecentralisedBelief:
    """Env ``index`` of a :class:`BatchedDecentralisedRBPF`: the team's view (the
    :class:`~slass_env.belief.base.Belief` estimates) and each robot's own filter
    (:meth:`robot_belief`). It has no central ``source_hypotheses``: a controller on a
    decentralised config reads each robot's own belief."""

    def __init__(self, batch: BatchedDecentralisedRBPF, index: int = 0):
        self._batch, self._i = batch, int(index)
        self.config = batch.config
        self.num_robots = batch.num_robots

    def robot_belief(self, robot: int) -> RBPF:
        """Robot ``robot``'s own RBPF (read-only view)."""
        return self._batch.robot_view(self._i, robot)

    @property
    def heard(self) -> np.ndarray:
        """(K, K) the latest cycle's links: ``[k, j]`` robot k heard robot j."""
        return readonly(self._batch.heard[self._i])

    @property
    def known_controls(self) -> np.ndarray:
        """(K, K, 2): ``[k, j]`` the latest control robot k heard from robot j."""
        return readonly(self._batch.known_controls[self._i])

    @property
    def known_stopped(self) -> np.ndarray:
        """(K, K): ``[k, j]`` robot k knows robot j has stopped."""
        return readonly(self._batch.known_stopped[self._i])

    @property
    def health(self) -> FilterHealth:
        return self._batch.healths[self._i]

    def stop_probability(self, radius: float | None = None) -> np.ndarray:
        """(K,): each robot's own belief that it is within ``radius`` (default the stop radius)."""
        return self._batch.stop_probabilities(radius)[self._i].copy()

    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        mean, cov = self._batch.robot_estimates()
        return mean[self._i].copy(), cov[self._i].copy()

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        mean, cov = self._batch.source_estimates()
        return mean[self._i].copy(), cov[self._i].copy()

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError(
            "a decentralised belief has no central hypotheses: read robot_belief(k).source_hypotheses()"
        )
