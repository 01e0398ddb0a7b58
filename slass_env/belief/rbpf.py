"""The paper's Rao-Blackwellised particle filter (eq. 6-9), batched over envs and particles.

Usable on its own, without the simulator: feed it the controls you applied and the ranges
you measured::

    belief = RBPF(SLASSConfig.paper(2), rng=0)
    for controls, src, rr in log:          # (K,2), (K,), (K(K-1)/2,)
        belief.update(src, rr)             # weight + resample (Algorithm 1, lines 1-4)
        belief.predict(controls)           # motion + source jitter (lines 7-8)
    mean, cov = belief.source_estimate()

:class:`BatchedRBPF` runs N such filters as one (leading env axis); :class:`RBPF` is
env 0 of a batch of one.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernels
from .base import ParticleBelief
from .batch import BatchedParticleBelief
from .likelihood import accumulate_range_loglik, pair_log_likelihood
from .resampling import effective_sample_size


class BatchedRBPF(BatchedParticleBelief):
    """N RBPFs (eq. 6-9) advanced as arrays; see :class:`RBPF` for the filter itself.

    State: robot particles ``(N, M_r, K, 2)``, ``log_robot_weights (N, M_r)``,
    ``log_source_weights (N, M_r, M_s)``; source particles stored coordinate-major,
    ``(2, N, M_r, M_s)``, so that the likelihood pass runs over contiguous rows.
    """

    def _source_sets(self) -> tuple[int, int]:
        return self.config.num_robot_particles, self.config.num_source_particles

    def _empty_store(self, n: int, r: int, s: int) -> np.ndarray:
        return np.empty((2, n, r, s))

    def _init_source(self, env: int) -> None:
        x0, y0, x1, y1 = self.config.area
        r, s = self._source_sets()
        self._source[:, env] = np.moveaxis(self.rngs[env].uniform((x0, y0), (x1, y1), size=(r, s, 2)), -1, 0)

    def _source_blocks(self) -> np.ndarray:
        return self._source.transpose(1, 0, 2, 3)

    def _store_index(self, envs: list[int]):
        return (slice(None), envs)

    def source_view(self, env: int) -> np.ndarray:
        return np.moveaxis(self._source[:, env], 0, -1)

    def _source_moment_inputs(self):
        return self._source[0], self._source[1], self.log_robot_weights, self.log_source_weights

    def _set_robots(self) -> np.ndarray:
        return self._robot_particles

    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """eq. (8)-(9) for every env, in the log domain, with the outlier gate and recovery."""
        self._estimates = {}
        n, m_r, m_s, k = self.num_envs, self.num_robot_particles, self.num_source_particles, self.num_robots
        model, rp = self.range_model, self._robot_particles
        keep_src, keep_rr = self._gate(z_src, z_rr)
        # source -> robot ranges over every (env, robot particle) row of M_s source particles
        acc = self._scratch("acc", (n * m_r, m_s))  # zeroed by the pass, row by row
        sx, sy = self._source[0].reshape(n * m_r, m_s), self._source[1].reshape(n * m_r, m_s)
        rx, ry = rp[..., 0].reshape(n * m_r, k), rp[..., 1].reshape(n * m_r, k)
        accumulate_range_loglik(acc, sx, sy, rx, ry, z_src, keep_src, model, self.robust, True)
        # robot -> robot ranges, (N, M_r)
        ll_rr = np.ascontiguousarray(
            np.broadcast_to(pair_log_likelihood(z_rr, rp, self._pairs, keep_rr, model, self.robust), (n, m_r))
        )
        # eq. 9 (source level; the -log(2 pi)/2 terms cancel) and the robot level:
        # log sum_j w_prev^(i,j) p(z | i, j)
        old_ws = self.log_source_weights
        log_ws, lin_s = self._spare("log_ws", old_ws), self._scratch("lin_s", old_ws.shape)
        flat = (n * m_r, m_s)
        lse_s = kernels.normalise_rows(old_ws.reshape(flat), acc, 0.5, log_ws.reshape(flat), lin_s.reshape(flat))
        log_marginal = lse_s.reshape(n, m_r)
        bad_rows = ~np.isfinite(log_marginal)
        if bad_rows.any():  # such a robot particle explains nothing: it gets zero weight
            log_ws[bad_rows] = old_ws[bad_rows]
            lin_s[bad_rows] = np.exp(old_ws[bad_rows])
        log_wr, lin_r = self._spare("log_wr", self.log_robot_weights), self._scratch("lin_r", (n, m_r))
        lse = kernels.normalise_rows(self.log_robot_weights + log_marginal, ll_rr, 1.0, log_wr, lin_r)
        reset = bad_rows.all(axis=1) | ~np.isfinite(lse)
        if reset.any():
            self._count_resets(reset)
            self._keep_old(reset, log_ws, lin_s, old_ws)
            self._keep_old(reset, log_wr, lin_r, self.log_robot_weights)
        self.log_source_weights, self._lin_source = log_ws, lin_s
        self.log_robot_weights, self._lin_robot = log_wr, lin_r

    def _resample(self) -> None:
        """Robot level, then the source level within each (copied) robot particle.

        Both levels' indices are composed into one gather of the source particles: source
        particle (i, j) after resampling is the old (a_i, b_ij), with a the robot-level and
        b the row-level systematic indices (:func:`~slass_env.belief.kernels.rbpf_resample`).
        """
        thr = self.config.resample_threshold
        n, m_r, m_s = self.num_envs, self.num_robot_particles, self.num_source_particles
        if thr >= 1.0:  # every level of every env: each env's robot uniform, then its row uniforms
            do_r = np.ones(n, dtype=bool)
            u = self._draw_uniforms(np.full(n, 1 + m_r), 1 + m_r)
            u_r, u_s = u[:, 0], u[:, 1:]
        else:
            do_r = effective_sample_size(self._lin_robot) < thr * m_r
            u_r = self._uniforms(do_r)
        a = np.empty((n, m_r), dtype=np.intp)
        a[:] = np.arange(m_r)
        if do_r.all():
            kernels.systematic_rows(self._lin_robot, u_r, a)
        elif do_r.any():
            sub = a[do_r]
            kernels.systematic_rows(self._lin_robot[do_r], u_r[do_r], sub)
            a[do_r] = sub
        if do_r.any():
            self.log_robot_weights[do_r] = -np.log(m_r)
        log_s = -np.log(m_s)
        if thr >= 1.0:  # the source log weights (a fresh array of this cycle's _weight) become log_s in the gather
            do_s = np.ones((n, m_r), dtype=bool)
        else:
            self.log_source_weights = np.take_along_axis(self.log_source_weights, a[:, :, None], axis=1)
            do_s = effective_sample_size(np.take_along_axis(self._lin_source, a[:, :, None], axis=1)) < thr * m_s
            self.log_source_weights[do_s] = -np.log(m_s)
            u_s = self._row_uniforms(do_s)
        self._count_resamples(do_r, do_s.sum(axis=1))
        if do_r.any() or do_s.any():
            new, robots = self._spare("store", self._source), self._spare("robots", self._robot_particles)
            # every env resampled both levels: all weights are equal, the estimate comes with the gather
            w = math.exp(self.log_robot_weights[0, 0]) * math.exp(log_s) if thr >= 1.0 else 0.0  # as kernels.moments
            mean, cov = np.empty((n, 2)), np.empty((n, 2, 2))
            args = (self._source, new, a, self._robot_particles, robots, w, mean, cov, self.log_source_weights, log_s)
            kernels.rbpf_resample(self._lin_source, u_s, do_s, *args)
            self._source, self._robot_particles = new, robots
            if w > 0:
                self._estimates["source"] = (mean, cov)


class RBPF(ParticleBelief):
    """Rao-Blackwellised particle filter over K robots and one source (eq. 6-9).

    State (all read-only views; copy before modifying):
        robot_particles  (M_r, K, 2): joint hypotheses x^(i) of the K robot positions.
        robot_weights    (M_r,): normalised w^(i).
        source_particles (M_r, M_s, 2): source hypotheses x0^(i,j) subordinate to x^(i).
        source_weights   (M_r, M_s): normalised w^(i,j), each row sums to 1.
    Weights are kept as logs (``log_robot_weights``, ``log_source_weights``).

    Initialisation (section II): every robot particle at the true starts
    (``robot_starts``, default ``config.robot_starts``); source particles i.i.d. uniform
    over ``config.area``.

    ``update(source_ranges, robot_ranges)`` (eq. 8-9 weights):
        w^(i,j) <- w^(i,j) p(z_src | x^(i), x0^(i,j))
        w^(i)   <- w^(i) p(z_rr | x^(i)) sum_j w^(i,j)_prev p(z_src | x^(i), x0^(i,j))
    then both levels are normalised and resampled systematically: the robot level first
    (a copied robot particle takes its whole source set along), then the source level
    within each robot particle, so that copies of a robot particle draw their source
    particles independently. A level is resampled when its effective sample size is below
    ``config.resample_threshold`` times its size (default 1.0: every cycle, as the paper).

    ``predict(controls)`` (eq. 4-5 and section IV): robot particles move by the motion
    model with the applied controls (a zero control means the robot stood still: no
    control error); source particles get the jitter N(0, sigma_s^2 I).

    Degeneracy and numerical faults, the documented answer:
        * weights live in the log domain and are normalised by their maximum, so a cycle
          in which every likelihood underflows in linear scale still has a valid posterior;
        * outlier gating: a range that no physically possible distance explains within
          ``gate_sigma`` (8) standard deviations is left out of the update
          (:func:`~slass_env.belief.likelihood.plausible_ranges`, ``health.gated_ranges``);
        * should a level's weights still come out all zero or non-finite, the cycle's
          update is skipped and the previous weights kept (``health.weight_resets``);
        * resampling with the source jitter and the motion noise re-diversifies the
          particles after each resampling.

    This is env 0 of a :class:`BatchedRBPF` of one env (``RBPF.view(batch, i)`` shows
    env i of any batch): the same code, and the same random numbers, as the batched env.
    """

    batched_class = BatchedRBPF

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The belief as the MI objective (eq. 10) reads it: ``(robot_positions (R,K,2),
        robot_weights (R,), source_particles (R,S,2), source_weights (R,S))``; here R = M_r."""
        return self.robot_particles, self.robot_weights, self.source_particles, self.source_weights
