"""A plain, readable reference implementation of the paper's RBPF step (eq. 6-9).

This is the yardstick the fast :class:`slass_env.RBPF` is tested against. It is written
the obvious way and independently of the package's filter code: particle arrays in their
natural layout, the likelihood from :meth:`slass_env.model.RangeModel.log_likelihood`,
log-domain weights normalised with :func:`scipy.special.logsumexp`, systematic
resampling with ``np.searchsorted``, and the source level resampled row by row in a
Python loop. Both levels are resampled on every cycle (the paper's choice). There is no
outlier gating and no recovery logic: it is meant for well-formed data.

Random-number use, in order (natural, and documented because one test relies on it):
    construction: ``rng.uniform(low, high, size=(M_r, M_s, 2))`` for the source prior;
    predict:      ``rng.standard_normal((M_r, K, 2))`` control errors, then (if
                  sigma_s2 > 0) ``rng.standard_normal((M_r, M_s, 2))`` source jitter;
    update:       one ``rng.random()`` for the robot level, then one ``rng.random()``
                  per robot particle, in order, for the source level.

Interface (same as :class:`slass_env.RBPF`):
    robot_particles (M_r, K, 2), robot_weights (M_r,),
    source_particles (M_r, M_s, 2), source_weights (M_r, M_s),
    predict(controls), update(source_ranges, robot_ranges=None),
    robot_estimate() -> (mean (K, 2), cov (K, 2, 2)),
    source_estimate() -> (mean (2,), cov (2, 2)).
Extra, for the tests: ``weight(source_ranges, robot_ranges)`` does the weight step of
``update`` without resampling; ``log_likelihoods(...)`` returns the per-particle terms.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from ..model.config import SLASSConfig


def systematic_indices(weights: np.ndarray, u: float) -> np.ndarray:
    """Systematic resampling (Arulampalam et al. 2002, Alg. 2) of normalised 1-D ``weights``
    with the single uniform ``u`` in [0, 1): pointers (u + i) / M, i = 0..M-1, each picks
    the particle j whose cumulative-weight bin [C_{j-1}, C_j) contains it."""
    m = len(weights)
    cumulative = np.cumsum(weights)
    pointers = (u + np.arange(m)) / m
    idx = np.searchsorted(cumulative, pointers, side="right")
    return np.minimum(idx, m - 1)  # round-off may leave C_{M-1} a hair below 1


class ReferenceRBPF:
    """Straightforward RBPF over K robots and one source, resampling both levels every cycle."""

    def __init__(self, config: SLASSConfig, rng: np.random.Generator | int | None = None):
        self.config = config
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.num_robots = config.num_robots
        self.num_robot_particles = config.num_robot_particles
        self.num_source_particles = config.num_source_particles
        K, M_r, M_s = self.num_robots, self.num_robot_particles, self.num_source_particles
        self.pairs = [(k1, k2) for k1 in range(K) for k2 in range(k1 + 1, K)]

        # every robot particle starts on the true start positions (section II)
        self.robot_particles = np.array([config.starts_array for _ in range(M_r)])  # (M_r, K, 2)
        # source particles uniform over the explored area
        x0, y0, x1, y1 = config.area
        self.source_particles = self.rng.uniform((x0, y0), (x1, y1), size=(M_r, M_s, 2))
        self.log_robot_weights = np.full(M_r, -np.log(M_r))
        self.log_source_weights = np.full((M_r, M_s), -np.log(M_s))

    # ----------------------------------------------------------------- weights
    @property
    def robot_weights(self) -> np.ndarray:
        return np.exp(self.log_robot_weights)

    @property
    def source_weights(self) -> np.ndarray:
        return np.exp(self.log_source_weights)

    # ----------------------------------------------------------------- prediction
    def predict(self, controls: ArrayLike) -> None:
        """x^(i)_k <- x^(i)_k + c_k + n, n ~ N(0, sigma_c^2 I), no error for c_k = 0 (eq. 3-4);
        source particles x0^(i,j) <- x0^(i,j) + N(0, sigma_s^2 I)."""
        cfg = self.config
        K, M_r, M_s = self.num_robots, self.num_robot_particles, self.num_source_particles
        c = np.asarray(controls, dtype=float)
        if c.shape != (K, 2) or not np.all(np.isfinite(c)):
            raise ValueError(f"controls must be finite with shape ({K}, 2)")
        noise = self.rng.standard_normal((M_r, K, 2)) * np.sqrt(cfg.sigma_c2)
        for k in range(K):
            if c[k, 0] == 0.0 and c[k, 1] == 0.0:  # a stopped robot stays put exactly
                noise[:, k, :] = 0.0
        self.robot_particles = self.robot_particles + c[None, :, :] + noise
        if cfg.sigma_s2 > 0:
            jitter = self.rng.standard_normal((M_r, M_s, 2)) * np.sqrt(cfg.sigma_s2)
            self.source_particles = self.source_particles + jitter

    # ----------------------------------------------------------------- update
    def _check_ranges(self, source_ranges, robot_ranges):
        K = self.num_robots
        P = len(self.pairs)
        z_src = np.asarray(source_ranges, dtype=float)
        z_rr = np.zeros(0) if robot_ranges is None else np.asarray(robot_ranges, dtype=float)
        if z_src.shape != (K,) or z_rr.shape != (P,):
            raise ValueError("wrong number of ranges")
        if not (np.all(np.isfinite(z_src)) and np.all(np.isfinite(z_rr))):
            raise ValueError("ranges must be finite")
        return z_src, z_rr

    def log_likelihoods(
        self, source_ranges: ArrayLike, robot_ranges: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(ll_src (M_r, M_s), ll_rr (M_r,))``: log p(z_src | x^(i), x0^(i,j)) summed over
        the K source ranges, and log p(z_rr | x^(i)) summed over the pairs (eq. 1-2)."""
        cfg = self.config
        z_src, z_rr = self._check_ranges(source_ranges, robot_ranges)
        model = cfg.range_model
        M_r, M_s = self.num_robot_particles, self.num_source_particles

        ll_src = np.zeros((M_r, M_s))
        for k in range(self.num_robots):
            robot_k = self.robot_particles[:, k, :]  # (M_r, 2)
            r = np.linalg.norm(self.source_particles - robot_k[:, None, :], axis=-1)  # (M_r, M_s)
            ll_src += model.log_likelihood(z_src[k], r)

        ll_rr = np.zeros(M_r)
        for p, (k1, k2) in enumerate(self.pairs):
            r = np.linalg.norm(self.robot_particles[:, k1, :] - self.robot_particles[:, k2, :], axis=-1)
            ll_rr += model.log_likelihood(z_rr[p], r)
        return ll_src, ll_rr

    def weight(self, source_ranges: ArrayLike, robot_ranges: ArrayLike | None = None) -> None:
        """The weight step (eq. 8-9), without resampling:

        w^(i,j) <- w^(i,j) p(z_src | x^(i), x0^(i,j)), normalised over j;
        w^(i)   <- w^(i) p(z_rr | x^(i)) sum_j w_prev^(i,j) p(z_src | x^(i), x0^(i,j)), normalised over i.
        """
        ll_src, ll_rr = self.log_likelihoods(source_ranges, robot_ranges)
        log_joint = self.log_source_weights + ll_src  # log w_prev^(i,j) p(z | i, j)
        log_marginal = logsumexp(log_joint, axis=1)  # log sum_j (...)
        self.log_source_weights = log_joint - log_marginal[:, None]
        log_wr = self.log_robot_weights + ll_rr + log_marginal
        self.log_robot_weights = log_wr - logsumexp(log_wr)

    def resample(self) -> None:
        """Robot level first (a copied robot particle takes its source set along), then the
        source set of every robot particle, one row at a time."""
        M_r, M_s = self.num_robot_particles, self.num_source_particles
        idx = systematic_indices(self.robot_weights, self.rng.random())
        self.robot_particles = self.robot_particles[idx]
        self.source_particles = self.source_particles[idx]
        self.log_source_weights = self.log_source_weights[idx]
        self.log_robot_weights = np.full(M_r, -np.log(M_r))

        new_sources = np.empty_like(self.source_particles)
        for i in range(M_r):
            j = systematic_indices(np.exp(self.log_source_weights[i]), self.rng.random())
            new_sources[i] = self.source_particles[i, j]
        self.source_particles = new_sources
        self.log_source_weights = np.full((M_r, M_s), -np.log(M_s))

    def update(self, source_ranges: ArrayLike, robot_ranges: ArrayLike | None = None) -> None:
        self.weight(source_ranges, robot_ranges)
        self.resample()

    # ----------------------------------------------------------------- estimates
    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (K, 2) and covariance (K, 2, 2) of the robot positions."""
        w = self.robot_weights
        mean = np.einsum("i,ikd->kd", w, self.robot_particles)
        d = self.robot_particles - mean
        cov = np.einsum("i,ika,ikb->kab", w, d, d)
        return mean, cov

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (2,) and covariance (2, 2) of the source, joint weights w^(i) w^(i,j)."""
        w = self.robot_weights[:, None] * self.source_weights  # (M_r, M_s)
        mean = np.einsum("ij,ijd->d", w, self.source_particles)
        d = self.source_particles - mean
        cov = np.einsum("ij,ija,ijb->ab", w, d, d)
        return mean, cov
