"""The paper's two-stage benchmark belief (section IV): robots first, then the source.

:class:`BatchedTwoStage` runs N such filters as one; :class:`TwoStageFilter` is env 0 of
a batch of one.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .base import ParticleBelief
from .batch import BatchedParticleBelief
from .likelihood import accumulate_range_loglik, pair_log_likelihood
from .resampling import effective_sample_size


class BatchedTwoStage(BatchedParticleBelief):
    """N two-stage filters advanced as arrays; see :class:`TwoStageFilter`.

    State: robot particles ``(N, M_r, K, 2)``, ``log_robot_weights (N, M_r)``; one source
    set of M_r * M_s particles per env, stored ``(N, 1, M_r M_s, 2)``, with
    ``log_source_weights (N, 1, M_r M_s)``.
    """

    def _source_sets(self) -> tuple[int, int]:
        if self.config.two_stage_budget == "per_hypothesis":
            return 1, self.config.num_source_particles
        return 1, self.config.num_robot_particles * self.config.num_source_particles

    def _empty_store(self, n: int, r: int, s: int) -> np.ndarray:
        return np.empty((n, r, s, 2))

    def _init_source(self, env: int) -> None:
        x0, y0, x1, y1 = self.config.area
        self._source[env] = self.rngs[env].uniform((x0, y0), (x1, y1), size=self._source.shape[1:])

    def _source_blocks(self) -> np.ndarray:
        return self._source

    def source_view(self, env: int) -> np.ndarray:
        return self._source[env]

    def _source_moment_inputs(self):
        return self._source[..., 0], self._source[..., 1], np.zeros((self.num_envs, 1)), self.log_source_weights

    def _set_robots(self) -> np.ndarray:
        return self.robot_estimates()[0][:, None]  # the stage-1 estimate carries the one source set

    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """Stage 1 with ``robot_ranges``, then stage 2 with ``source_ranges`` from the stage-1 mean."""
        self._estimates = {}
        n, m_r, s = self.num_envs, self.num_robot_particles, self.num_source_particles
        model = self.range_model
        keep_src, keep_rr = self._gate(z_src, z_rr)
        # stage 1: robots from the inter-robot ranges
        has_rr = keep_rr.any(axis=1)
        if has_rr.any():
            ll_rr = pair_log_likelihood(z_rr, self._robot_particles, self._pairs, keep_rr, model, self.robust)
            ll_rr = np.ascontiguousarray(np.broadcast_to(ll_rr, (n, m_r)))
            log_wr, lin_r = self._spare("log_wr", self.log_robot_weights), self._scratch("lin_r", (n, m_r))
            lse = kernels.normalise_rows(self.log_robot_weights, ll_rr, 1.0, log_wr, lin_r)
            self._count_resets(has_rr & ~np.isfinite(lse))
            self._keep_old(~(has_rr & np.isfinite(lse)), log_wr, lin_r, self.log_robot_weights)
            self.log_robot_weights, self._lin_robot = log_wr, lin_r
        else:
            self._lin_robot = np.exp(self.log_robot_weights)
        # stage 2: the source, taking the stage-1 estimate as the truth
        has_src = keep_src.any(axis=1)
        if has_src.any():
            self._estimates = {}
            robots = self.robot_estimates()[0]
            acc = self._scratch("acc", (n, s))
            acc.fill(0.0)
            src = self._source[:, 0]
            rx, ry = robots[..., 0], robots[..., 1]
            accumulate_range_loglik(acc, src[..., 0], src[..., 1], rx, ry, z_src, keep_src, model, self.robust)
            old = self.log_source_weights[:, 0]
            log_ws, lin_s = self._spare("log_ws", self.log_source_weights), self._scratch("lin_s", (n, 1, s))
            lse = kernels.normalise_rows(old, acc, 0.5, log_ws[:, 0], lin_s[:, 0])
            self._count_resets(has_src & ~np.isfinite(lse))
            self._keep_old(~(has_src & np.isfinite(lse)), log_ws[:, 0], lin_s[:, 0], old)
            self.log_source_weights, self._lin_source = log_ws, lin_s
        else:
            self._lin_source = np.exp(self.log_source_weights)
        self._estimates = {}

    def _resample(self) -> None:
        thr = self.config.resample_threshold
        n, m_r, s = self.num_envs, self.num_robot_particles, self.num_source_particles
        w_s = self._lin_source[:, 0]
        if thr >= 1.0:  # both levels of every env: each env's robot uniform, then its source uniform
            do_r = do_s = np.ones(n, dtype=bool)
            u_r, u_s = self._draw_uniforms(np.full(n, 2), 2).T
        else:
            do_r = effective_sample_size(self._lin_robot) < thr * m_r
            u_r = self._uniforms(do_r)
            do_s = effective_sample_size(w_s) < thr * s
            u_s = self._uniforms(do_s)
        if do_r.any():
            a = _indices(self._lin_robot, u_r, do_r)
            self._robot_particles = np.take_along_axis(self._robot_particles, a[:, :, None, None], axis=1)
            self.log_robot_weights[do_r] = -np.log(m_r)
        if do_s.any():
            b = _indices(w_s, u_s, do_s)
            self._source = np.take_along_axis(self._source, b[:, None, :, None], axis=2)
            self.log_source_weights[do_s] = -np.log(s)
        self._count_resamples(do_r, do_s)


def _indices(w: np.ndarray, u: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(N, M) systematic indices of the rows in the mask ``rows``, the identity elsewhere."""
    idx = np.empty(w.shape, dtype=np.intp)
    idx[:] = np.arange(w.shape[1])
    sub = idx[rows]
    kernels.systematic_rows(np.ascontiguousarray(w[rows]), u[rows], sub)
    idx[rows] = sub
    return idx


class TwoStageFilter(ParticleBelief):
    """Two-stage belief: a conventional robot particle filter, then a source filter that
    takes the robot estimates as the true robot positions. Same interface as :class:`RBPF`.

    Stage 1, robots: M_r = ``config.num_robot_particles`` joint hypotheses of the K robot
    positions, moved by the motion model (eq. 4) and weighted by the inter-robot ranges
    only (eq. 1 over the K(K-1)/2 pairs). The source ranges are not used here: with K = 1
    this stage is dead reckoning. It has the RBPF's robot-level particle count, so the
    two beliefs spend the same effort on the robots.

    Stage 2, source: M_r * M_s particles, weighted by the source ranges measured from the
    stage-1 weighted mean as if it were the truth. It has as many source hypotheses as
    the RBPF holds in all (M_r x M_s), so the comparison isolates the factorisation (the
    RBPF conditions each source set on its own robot hypothesis), not the particle budget.
    ``SLASSConfig(two_stage_budget="per_hypothesis")`` gives it M_s particles instead, the
    RBPF's budget per robot hypothesis.

    State arrays, in the RBPF's shapes where they mean the same:
        robot_particles (M_r, K, 2), robot_weights (M_r,),
        source_particles (1, M_r * M_s, 2), source_weights (1, M_r * M_s):
    a single robot hypothesis (the stage-1 estimate) carries the source set.
    Resampling, jitter, log-domain weights, outlier gating and recovery as in :class:`RBPF`.

    This is env 0 of a :class:`BatchedTwoStage` of one env.
    """

    batched_class = BatchedTwoStage

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`RBPF.source_hypotheses`, with the stage-1 estimate as the one robot
        hypothesis: ``(robots (1,K,2), [1.0], source_particles (1,N,2), source_weights (1,N))``."""
        robots, _ = self.robot_estimate()
        return robots[None], np.ones(1), self.source_particles, self.source_weights
