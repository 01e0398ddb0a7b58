"""The paper's Rao-Blackwellised particle filter (eq. 6-9), vectorised over particles.

Usable on its own, without the simulator: feed it the controls you applied and the ranges
you measured::

    belief = RBPF(SLASSConfig.paper(2), rng=0)
    for controls, src, rr in log:          # (K,2), (K,), (K(K-1)/2,)
        belief.update(src, rr)             # weight + resample (Algorithm 1, lines 1-4)
        belief.predict(controls)           # motion + source jitter (lines 7-8)
    mean, cov = belief.source_estimate()
"""

from __future__ import annotations

import numpy as np

from .base import ParticleBelief
from .likelihood import accumulate_range_loglik, normalise_log, pair_log_likelihood
from .resampling import effective_sample_size, systematic_resample, systematic_resample_rows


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
          (:func:`~slass_env.filter_common.plausible_ranges`, ``health.gated_ranges``);
        * should a level's weights still come out all zero or non-finite, the cycle's
          update is skipped and the previous weights kept (``health.weight_resets``);
        * resampling with the source jitter and the motion noise re-diversifies the
          particles after each resampling.
    """

    # source particles are stored coordinate-major, (2, M_r, M_s), so that the per-robot
    # likelihood passes run over contiguous (M_r, M_s) planes
    def _source_sets(self) -> tuple[int, int]:
        return self.config.num_robot_particles, self.config.num_source_particles

    def _initial_source_store(self, r: int, s: int) -> np.ndarray:
        x0, y0, x1, y1 = self.config.area
        return np.moveaxis(self.rng.uniform((x0, y0), (x1, y1), size=(r, s, 2)), -1, 0).copy()

    def _source_view(self) -> np.ndarray:
        return np.moveaxis(self._source, 0, -1)

    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        model = self.range_model
        rp = self._robot_particles
        sx, sy = self._source
        keep_src, keep_rr = self._gate(z_src, z_rr)
        # source -> robot k ranges, one contiguous (M_r, M_s) plane per robot, in place
        ll_src = np.zeros(sx.shape)
        for k in np.flatnonzero(keep_src):
            accumulate_range_loglik(ll_src, sx, sy, rp[:, k, 0:1], rp[:, k, 1:2], z_src[k], model)
        ll_src *= 0.5  # the -log(2 pi)/2 terms are the same for every particle: they cancel in the normalisation
        # robot -> robot ranges, (M_r, P)
        ll_rr = pair_log_likelihood(z_rr, rp, self._pairs, keep_rr, model)
        # eq. 9 (source level) and the robot level: log sum_j w_prev^(i,j) p(z | i, j)
        new_log_ws, log_marginal = normalise_log(self.log_source_weights + ll_src, axis=1)
        bad_rows = ~np.isfinite(log_marginal)
        if bad_rows.all():
            self.health.weight_resets += 1
            return
        if bad_rows.any():  # such a robot particle explains nothing: it gets zero weight
            new_log_ws[bad_rows] = self.log_source_weights[bad_rows]
        log_wr, lse = normalise_log(self.log_robot_weights + log_marginal + ll_rr)
        if not np.isfinite(lse):
            self.health.weight_resets += 1
            return
        self.log_source_weights = new_log_ws
        self.log_robot_weights = log_wr

    def _resample(self) -> None:
        """Robot level, then source level within each (copied) robot particle.

        Both levels' indices are composed into one flat index, so the source particles are
        gathered once: source particle (i, j) after resampling is the old
        (a_i, b_ij), with a the robot-level and b the row-level systematic indices.
        """
        thr = self.config.resample_threshold
        m_r, m_s = self.log_source_weights.shape
        w_r = np.exp(self.log_robot_weights)
        a = None
        if thr >= 1.0 or effective_sample_size(w_r) < thr * m_r:
            a = systematic_resample(w_r, self.rng)
            self._robot_particles = self._robot_particles[a]
            self.log_source_weights = self.log_source_weights[a]
            self.log_robot_weights = np.full(m_r, -np.log(m_r))
            self.health.robot_resamples += 1
        w_s = np.exp(self.log_source_weights)
        if thr >= 1.0:
            rows = np.arange(m_r)
        else:
            rows = np.flatnonzero(effective_sample_size(w_s) < thr * m_s)
        flat = np.arange(m_r * m_s).reshape(m_r, m_s) if a is None else (a[:, None] * m_s + np.arange(m_s)[None, :])
        if rows.size:
            b = systematic_resample_rows(w_s[rows], self.rng)
            base = (np.arange(m_r) if a is None else a)[rows]
            flat[rows] = base[:, None] * m_s + b
            self.log_source_weights[rows] = -np.log(m_s)
            self.health.source_resamples += int(rows.size)
        if a is not None or rows.size:
            self._source = self._source.reshape(2, -1)[:, flat.ravel()].reshape(2, m_r, m_s)

    def _source_points_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """All M_r * M_s source particles (N, 2) with their joint weights w^(i) w^(i,j)."""
        return self._source.reshape(2, -1).T, (self.robot_weights[:, None] * self.source_weights).ravel()

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The belief as the MI objective (eq. 10) reads it: ``(robot_positions (R,K,2),
        robot_weights (R,), source_particles (R,S,2), source_weights (R,S))``; here R = M_r."""
        return self.robot_particles, self.robot_weights, self.source_particles, self.source_weights
