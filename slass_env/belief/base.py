"""The one belief interface (:class:`Belief`) and what the particle beliefs share
(:class:`ParticleBelief`: construction, prediction, the update's outline, estimates).

Policies, the task core and the observations read a belief only through :class:`Belief`.
A new belief (a robust likelihood, a decentralised one) subclasses
:class:`ParticleBelief`, implements ``_initial_source_store``, ``_weight``,
``_resample``, ``_source_points_and_weights`` and ``source_hypotheses``, and registers
itself with :func:`slass_env.belief.register_belief`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Protocol, runtime_checkable

import numpy as np

from ..model.checks import check_array, check_controls, check_ranges
from ..model.config import SLASSConfig
from ..model.geometry import pair_indices
from ..model.motion import motion_step
from .health import FilterHealth
from .likelihood import gate_ranges
from .resampling import effective_sample_size


@runtime_checkable
class Belief(Protocol):
    """What a belief over the K robots and the source offers (eq. 6-9).

    ``predict(controls (K, 2))`` propagates by the applied controls (eq. 4-5);
    ``update(source_ranges (K,), robot_ranges (K(K-1)/2,))`` weights and resamples;
    ``robot_estimate()`` -> ``(mean (K, 2), cov (K, 2, 2))``; ``source_estimate()`` ->
    ``(mean (2,), cov (2, 2))``; ``source_hypotheses()`` -> the particle views the MI
    controller reads (eq. 10): ``(robot_positions (R, K, 2), robot_weights (R,),
    source_particles (R, S, 2), source_weights (R, S))``; ``health`` the recovery record.
    """

    config: SLASSConfig
    num_robots: int
    health: FilterHealth

    @property
    def robot_particles(self) -> np.ndarray: ...

    @property
    def robot_weights(self) -> np.ndarray: ...

    @property
    def source_particles(self) -> np.ndarray: ...

    @property
    def source_weights(self) -> np.ndarray: ...

    def predict(self, controls) -> None: ...

    def update(self, source_ranges, robot_ranges=None) -> None: ...

    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]: ...

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]: ...

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``."""
    v = a.view()
    v.flags.writeable = False
    return v


def weighted_mean_cov(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and covariance of ``points (N, ..., 2)`` with normalised ``weights (N,)``.

    Returns ``mean (..., 2)`` and ``cov (..., 2, 2)``.
    """
    flat = points.reshape(points.shape[0], -1)
    mean = weights @ flat
    d = flat - mean
    wd = d * weights[:, None]
    lead = points.shape[1:-1]
    dd = d.reshape((points.shape[0], -1, 2))
    wdd = wd.reshape(dd.shape)
    cov = np.einsum("nai,naj->aij", wdd, dd) if lead else wdd[:, 0].T @ dd[:, 0]
    return mean.reshape(points.shape[1:]), cov.reshape(lead + (2, 2))


class ParticleBelief(ABC):
    """Robot particles x^(i) (M_r, K, 2) with log weights, and R source sets of S particles.

    Construction (section II): every robot particle on the true starts (``robot_starts``,
    default ``config.robot_starts``), source particles i.i.d. uniform over
    ``config.area``, uniform weights. :meth:`predict` is eq. (4)-(5) and the source jitter
    of section IV; :meth:`update` checks the ranges, runs the subclass's ``_weight`` (with
    the outlier gate of :meth:`_gate`) and ``_resample``. Estimates are cached until the
    particles next change; returned arrays are fresh copies.

    Subclasses keep their source particles in ``self._source``, in whatever layout their
    kernels want (its shape is the shape of the source jitter drawn), with log weights
    ``self.log_source_weights (R, S)``.
    """

    def __init__(
        self,
        config: SLASSConfig,
        rng: np.random.Generator | int | None = None,
        *,
        robot_starts=None,
        gate_sigma: float = 8.0,
    ):
        if not isinstance(config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig, got {type(config).__name__}")
        if not gate_sigma > 0:
            raise ValueError(f"gate_sigma must be > 0, got {gate_sigma!r}")
        self.config = config
        self.range_model = config.range_model
        self.rng = as_rng(rng)
        self.gate_sigma = float(gate_sigma)
        self.num_robots = k = config.num_robots
        self.num_robot_particles = m_r = config.num_robot_particles
        starts = config.starts_array if robot_starts is None else check_array("robot_starts", robot_starts, (k, 2))
        self._pairs = pair_indices(k)
        self._robot_particles = np.broadcast_to(starts, (m_r, k, 2)).copy()
        r, s = self._source_sets()
        self.num_source_particles = s
        self._source = self._initial_source_store(r, s)
        self.log_robot_weights = np.full(m_r, -np.log(m_r))
        self.log_source_weights = np.full((r, s), -np.log(s))
        self.health = FilterHealth()
        self._estimates: dict = {}  # cache of the estimates, cleared whenever the particles change

    # ----------------------------------------------------------------- layout (subclass)
    @abstractmethod
    def _source_sets(self) -> tuple[int, int]:
        """(R, S): the number of source sets and the particles per set."""

    @abstractmethod
    def _initial_source_store(self, r: int, s: int) -> np.ndarray:
        """The prior source particles, uniform over the area, in the subclass's layout."""

    @abstractmethod
    def _source_view(self) -> np.ndarray:
        """The source particles as (R, S, 2) (a view of the store where possible)."""

    # ----------------------------------------------------------------- state views
    @property
    def robot_particles(self) -> np.ndarray:
        """(M_r, K, 2) joint hypotheses of the robot positions, read-only."""
        return readonly(self._robot_particles)

    @property
    def source_particles(self) -> np.ndarray:
        """(R, S, 2) source hypotheses, read-only."""
        return readonly(self._source_view())

    robot_weights = property(lambda self: np.exp(self.log_robot_weights), doc="normalised w^(i), (M_r,)")
    source_weights = property(lambda self: np.exp(self.log_source_weights), doc="normalised source weights (R, S)")

    # ----------------------------------------------------------------- filtering
    def predict(self, controls) -> None:
        """Propagate the particles by the applied ``controls (K, 2)`` (eq. 4-5).

        Robot particles move by the motion model (a zero control means the robot stood
        still: no control error); source particles get the jitter N(0, sigma_s^2 I).
        """
        c = check_controls(controls, self.num_robots)
        cfg = self.config
        self._estimates = {}
        self._robot_particles = motion_step(self._robot_particles, c, cfg.sigma_c2, self.rng)
        if cfg.sigma_s2 > 0:
            jitter = self.rng.standard_normal(self._source.shape)
            jitter *= np.sqrt(cfg.sigma_s2)
            self._source += jitter

    def update(self, source_ranges, robot_ranges=None) -> None:
        """Weight by the ranges of one cycle (eq. 2, 8-9), normalise and resample.

        ``source_ranges (K,)``: source -> robot k; ``robot_ranges (K(K-1)/2,)``: pairs in
        the order (0,1), (0,2), ..., (1,2), ... (may be omitted for K = 1).
        """
        z_src, z_rr = check_ranges(source_ranges, robot_ranges, self.num_robots)
        self._estimates = {}
        self._weight(z_src, z_rr)
        self._resample()
        self._estimates = {}

    def _gate(self, z_src: np.ndarray, z_rr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The outlier gate of this cycle (:func:`~slass_env.belief.likelihood.gate_ranges`)."""
        self.health.last_gated = []
        return gate_ranges(
            z_src,
            z_rr,
            self._robot_particles,
            self._pairs,
            self.config.area,
            self.range_model,
            self.gate_sigma,
            self.health,
        )

    @abstractmethod
    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """The weight step of one cycle (gating included), without resampling."""

    @abstractmethod
    def _resample(self) -> None:
        """Resampling of both levels, as the config's ``resample_threshold`` says."""

    @abstractmethod
    def _source_points_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """All source particles (N, 2) with their joint weights (N,)."""

    @abstractmethod
    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The belief as the MI objective (eq. 10) reads it (see :class:`Belief`)."""

    # ----------------------------------------------------------------- estimates
    def _cached(self, key, compute):
        if key not in self._estimates:
            self._estimates[key] = compute()
        return tuple(a.copy() for a in self._estimates[key])

    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (K, 2) and covariance (K, 2, 2) of the robot positions."""
        return self._cached("robots", lambda: weighted_mean_cov(self._robot_particles, self.robot_weights))

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (2,) and covariance (2, 2) of the source position."""
        return self._cached("source", lambda: weighted_mean_cov(*self._source_points_and_weights()))

    def robot_ess(self) -> float:
        """Effective sample size of the robot level."""
        return float(effective_sample_size(self.robot_weights))

    def source_ess(self) -> np.ndarray:
        """Effective sample size of each source set."""
        return effective_sample_size(self.source_weights)
