"""The paper's two-stage benchmark belief (section IV): robots first, then the source."""

from __future__ import annotations

import numpy as np

from .base import ParticleBelief
from .likelihood import accumulate_range_loglik, normalise_log, pair_log_likelihood
from .resampling import effective_sample_size, systematic_resample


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

    State arrays, in the RBPF's shapes where they mean the same:
        robot_particles (M_r, K, 2), robot_weights (M_r,),
        source_particles (1, M_r * M_s, 2), source_weights (1, M_r * M_s):
    a single robot hypothesis (the stage-1 estimate) carries the source set.
    Resampling, jitter, log-domain weights, outlier gating and recovery as in :class:`RBPF`.
    """

    def _source_sets(self) -> tuple[int, int]:
        return 1, self.config.num_robot_particles * self.config.num_source_particles

    def _initial_source_store(self, r: int, s: int) -> np.ndarray:
        x0, y0, x1, y1 = self.config.area
        return self.rng.uniform((x0, y0), (x1, y1), size=(r, s, 2))

    def _source_view(self) -> np.ndarray:
        return self._source

    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """Stage 1 with ``robot_ranges``, then stage 2 with ``source_ranges`` from the stage-1 mean."""
        model = self.range_model
        keep_src, keep_rr = self._gate(z_src, z_rr)
        # stage 1: robots from the inter-robot ranges
        if keep_rr.any():
            ll_rr = pair_log_likelihood(z_rr, self._robot_particles, self._pairs, keep_rr, model)
            logw, lse = normalise_log(self.log_robot_weights + ll_rr)
            if np.isfinite(lse):
                self.log_robot_weights = logw
            else:
                self.health.weight_resets += 1
        # stage 2: the source, taking the stage-1 estimate as the truth
        if keep_src.any():
            self._estimates = {}
            robots, _ = self.robot_estimate()
            ll = np.zeros(self.num_source_particles)
            sx, sy = self._source[0, :, 0], self._source[0, :, 1]
            for k in np.flatnonzero(keep_src):
                accumulate_range_loglik(ll, sx, sy, robots[k, 0], robots[k, 1], z_src[k], model)
            logw, lse = normalise_log(self.log_source_weights + 0.5 * ll[None, :], axis=1)
            if np.all(np.isfinite(lse)):
                self.log_source_weights = logw
            else:
                self.health.weight_resets += 1

    def _resample(self) -> None:
        thr = self.config.resample_threshold
        w = np.exp(self.log_robot_weights)
        m = w.shape[0]
        if thr >= 1.0 or effective_sample_size(w) < thr * m:
            self._robot_particles = self._robot_particles[systematic_resample(w, self.rng)]
            self.log_robot_weights = np.full(m, -np.log(m))
            self.health.robot_resamples += 1
        w = np.exp(self.log_source_weights[0])
        m = w.shape[0]
        if thr >= 1.0 or effective_sample_size(w) < thr * m:
            self._source = self._source[:, systematic_resample(w, self.rng)]
            self.log_source_weights = np.full((1, m), -np.log(m))
            self.health.source_resamples += 1

    def _source_points_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        return self._source[0], self.source_weights[0]

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`RBPF.source_hypotheses`, with the stage-1 estimate as the one robot
        hypothesis: ``(robots (1,K,2), [1.0], source_particles (1,N,2), source_weights (1,N))``."""
        robots, _ = self.robot_estimate()
        return robots[None], np.ones(1), self.source_particles, self.source_weights
