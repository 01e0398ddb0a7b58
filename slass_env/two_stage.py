"""The paper's two-stage benchmark belief (section IV): robots first, then the source."""

from __future__ import annotations

import numpy as np

from .config import SLASSConfig
from .filter_common import (
    BeliefEstimates,
    accumulate_range_loglik,
    FilterHealth,
    as_rng,
    check_controls,
    check_ranges,
    gate_ranges,
    normalise_log,
    range_terms,
)
from .models import distances, motion_step, pair_indices
from .rbpf import _readonly
from .resampling import effective_sample_size, systematic_resample


class TwoStageFilter(BeliefEstimates):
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

    def __init__(self, config: SLASSConfig, rng: np.random.Generator | int | None = None, *, gate_sigma: float = 8.0):
        if not isinstance(config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig, got {type(config).__name__}")
        if not gate_sigma > 0:
            raise ValueError(f"gate_sigma must be > 0, got {gate_sigma!r}")
        self.config = config
        self.rng = as_rng(rng)
        self.gate_sigma = float(gate_sigma)
        self.num_robots = k = config.num_robots
        self.num_robot_particles = m_r = config.num_robot_particles
        self.num_source_particles = n_s = config.num_robot_particles * config.num_source_particles
        self._pairs = pair_indices(k)
        self._robot_particles = np.broadcast_to(config.starts_array, (m_r, k, 2)).copy()
        x0, y0, x1, y1 = config.area
        self._source_particles = self.rng.uniform((x0, y0), (x1, y1), size=(1, n_s, 2))
        self.log_robot_weights = np.full(m_r, -np.log(m_r))
        self.log_source_weights = np.full((1, n_s), -np.log(n_s))
        self.health = FilterHealth()
        self._estimates: dict = {}  # cache of the estimates, cleared whenever the particles change

    robot_particles = property(lambda self: _readonly(self._robot_particles))
    source_particles = property(lambda self: _readonly(self._source_particles))

    def predict(self, controls) -> None:
        """Move the robot particles (eq. 4) and jitter the source particles."""
        c = check_controls(controls, self.num_robots)
        cfg = self.config
        self._estimates = {}
        self._robot_particles = motion_step(self._robot_particles, c, cfg.sigma_c2, self.rng)
        if cfg.sigma_s2 > 0:
            jitter = self.rng.standard_normal(self._source_particles.shape)
            jitter *= np.sqrt(cfg.sigma_s2)
            self._source_particles += jitter

    def update(self, source_ranges, robot_ranges=None) -> None:
        """Stage 1 with ``robot_ranges``, then stage 2 with ``source_ranges`` from the stage-1 mean."""
        z_src, z_rr = check_ranges(source_ranges, robot_ranges, self.num_robots)
        self._estimates = {}
        cfg = self.config
        self.health.last_gated = []
        keep_src, keep_rr = gate_ranges(z_src, z_rr, self._robot_particles, self._pairs, cfg, self.gate_sigma, self.health)
        # stage 1: robots from the inter-robot ranges
        if keep_rr.any():
            k1, k2 = self._pairs[0][keep_rr], self._pairs[1][keep_rr]
            rp = self._robot_particles
            log_var, d2 = range_terms(z_rr[keep_rr], distances(rp[:, k1], rp[:, k2]), cfg)
            logw, lse = normalise_log(self.log_robot_weights - 0.5 * np.sum(log_var + d2, axis=-1))
            if np.isfinite(lse):
                self.log_robot_weights = logw
            else:
                self.health.weight_resets += 1
        # stage 2: the source, taking the stage-1 estimate as the truth
        if keep_src.any():
            robots, _ = self.robot_estimate()
            ll = np.zeros(self.num_source_particles)
            sx, sy = self._source_particles[0, :, 0], self._source_particles[0, :, 1]
            for k in np.flatnonzero(keep_src):
                accumulate_range_loglik(ll, sx, sy, robots[k, 0], robots[k, 1], z_src[k], cfg)
            logw, lse = normalise_log(self.log_source_weights + 0.5 * ll[None, :], axis=1)
            if np.all(np.isfinite(lse)):
                self.log_source_weights = logw
            else:
                self.health.weight_resets += 1
        self._resample()
        self._estimates = {}  # stage 2 read the pre-resampling robot estimate

    def _resample(self) -> None:
        thr = self.config.resample_threshold
        for name, parts in (("robot", "_robot_particles"), ("source", "_source_particles")):
            logw = self.log_robot_weights if name == "robot" else self.log_source_weights[0]
            w = np.exp(logw)
            m = w.shape[0]
            if thr >= 1.0 or effective_sample_size(w) < thr * m:
                idx = systematic_resample(w, self.rng)
                if name == "robot":
                    self._robot_particles = self._robot_particles[idx]
                    self.log_robot_weights = np.full(m, -np.log(m))
                    self.health.robot_resamples += 1
                else:
                    self._source_particles = self._source_particles[:, idx]
                    self.log_source_weights = np.full((1, m), -np.log(m))
                    self.health.source_resamples += 1

    def _source_points_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        return self._source_particles[0], self.source_weights[0]

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`RBPF.source_hypotheses`, with the stage-1 estimate as the one robot
        hypothesis: ``(robots (1,K,2), [1.0], source_particles (1,N,2), source_weights (1,N))``."""
        robots, _ = self.robot_estimate()
        return robots[None], np.ones(1), self.source_particles, self.source_weights
