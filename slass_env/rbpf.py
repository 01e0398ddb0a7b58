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
from .resampling import effective_sample_size, systematic_resample, systematic_resample_rows


class RBPF(BeliefEstimates):
    """Rao-Blackwellised particle filter over K robots and one source (eq. 6-9).

    State (all read-only views; copy before modifying):
        robot_particles  (M_r, K, 2): joint hypotheses x^(i) of the K robot positions.
        robot_weights    (M_r,): normalised w^(i).
        source_particles (M_r, M_s, 2): source hypotheses x0^(i,j) subordinate to x^(i).
        source_weights   (M_r, M_s): normalised w^(i,j), each row sums to 1.
    Weights are kept as logs (``log_robot_weights``, ``log_source_weights``).

    Initialisation (section II): every robot particle at the true starts
    ``config.robot_starts``; source particles i.i.d. uniform over ``config.area``.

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
        self.num_source_particles = m_s = config.num_source_particles
        self._pairs = pair_indices(k)
        self._robot_particles = np.broadcast_to(config.starts_array, (m_r, k, 2)).copy()
        x0, y0, x1, y1 = config.area
        # source particles are stored coordinate-major, (2, M_r, M_s), so that the per-robot
        # likelihood passes run over contiguous (M_r, M_s) planes
        self._source_xy = np.moveaxis(self.rng.uniform((x0, y0), (x1, y1), size=(m_r, m_s, 2)), -1, 0).copy()
        self.log_robot_weights = np.full(m_r, -np.log(m_r))
        self.log_source_weights = np.full((m_r, m_s), -np.log(m_s))
        self.health = FilterHealth()
        self._estimates: dict = {}  # cache of the estimates, cleared whenever the particles change

    # ----------------------------------------------------------------- state views
    @property
    def robot_particles(self) -> np.ndarray:
        return _readonly(self._robot_particles)

    @property
    def source_particles(self) -> np.ndarray:
        return _readonly(np.moveaxis(self._source_xy, 0, -1))


    # ----------------------------------------------------------------- filtering
    def predict(self, controls) -> None:
        """Propagate the particles by the applied ``controls (K, 2)`` (eq. 4-5)."""
        c = check_controls(controls, self.num_robots)
        cfg = self.config
        self._estimates = {}
        self._robot_particles = motion_step(self._robot_particles, c, cfg.sigma_c2, self.rng)
        if cfg.sigma_s2 > 0:
            jitter = self.rng.standard_normal(self._source_xy.shape)
            jitter *= np.sqrt(cfg.sigma_s2)
            self._source_xy += jitter

    def update(self, source_ranges, robot_ranges=None) -> None:
        """Weight by the ranges of one cycle (eq. 2, 8-9), normalise and resample.

        ``source_ranges (K,)``: source -> robot k; ``robot_ranges (K(K-1)/2,)``: pairs in
        the order (0,1), (0,2), ..., (1,2), ... (may be omitted for K = 1).
        """
        z_src, z_rr = check_ranges(source_ranges, robot_ranges, self.num_robots)
        self._estimates = {}
        self._weight(z_src, z_rr)
        self._resample()

    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        cfg = self.config
        rp = self._robot_particles
        sx, sy = self._source_xy
        self.health.last_gated = []
        keep_src, keep_rr = gate_ranges(z_src, z_rr, rp, self._pairs, cfg, self.gate_sigma, self.health)
        # source -> robot k ranges, one contiguous (M_r, M_s) plane per robot, in place
        ll_src = np.zeros(sx.shape)
        for k in np.flatnonzero(keep_src):
            accumulate_range_loglik(ll_src, sx, sy, rp[:, k, 0:1], rp[:, k, 1:2], z_src[k], cfg)
        ll_src *= 0.5  # the -log(2 pi)/2 terms are the same for every particle: they cancel in the normalisation
        # robot -> robot ranges, (M_r, P)
        ll_rr = np.zeros(rp.shape[0])
        if keep_rr.any():
            k1, k2 = self._pairs[0][keep_rr], self._pairs[1][keep_rr]
            log_var, d2 = range_terms(z_rr[keep_rr], distances(rp[:, k1], rp[:, k2]), cfg)
            ll_rr = -0.5 * np.sum(log_var + d2, axis=-1)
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
            self._source_xy = self._source_xy.reshape(2, -1)[:, flat.ravel()].reshape(2, m_r, m_s)

    def _source_points_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """All M_r * M_s source particles (N, 2) with their joint weights w^(i) w^(i,j)."""
        return self._source_xy.reshape(2, -1).T, (self.robot_weights[:, None] * self.source_weights).ravel()

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The belief as the MI objective (eq. 10) reads it: ``(robot_positions (R,K,2),
        robot_weights (R,), source_particles (R,S,2), source_weights (R,S))``; here R = M_r."""
        return self.robot_particles, self.robot_weights, self.source_particles, self.source_weights


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v
