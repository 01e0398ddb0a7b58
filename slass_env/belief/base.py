"""The one belief interface (:class:`Belief`) and the single-env particle belief
(:class:`ParticleBelief`: env i of a :class:`~slass_env.belief.batch.BatchedParticleBelief`).

Policies, the task core and the observations read a belief only through :class:`Belief`.
A new particle belief (a robust likelihood, a decentralised one) subclasses
:class:`~slass_env.belief.batch.BatchedParticleBelief` (the batched arrays and kernels),
adds a :class:`ParticleBelief` subclass naming it as ``batched_class`` (the single-env
interface, for free) with its ``source_hypotheses``, and registers the latter with
:func:`slass_env.belief.register_belief`.
"""

from __future__ import annotations

import copy
from typing import ClassVar, Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ..model.checks import check_array, check_controls, check_ranges
from ..model.config import SLASSConfig
from .batch import BatchedParticleBelief, as_rng
from .health import FilterHealth


@runtime_checkable
class Belief(Protocol):
    """What a belief over the K robots and the source offers (eq. 6-9).

    ``predict(controls (K, 2))`` propagates by the applied controls (eq. 4-5);
    ``update(source_ranges (K,), robot_ranges (K(K-1)/2,))`` weights and resamples;
    ``robot_estimate()`` -> ``(mean (K, 2), cov (K, 2, 2))``; ``source_estimate()`` ->
    ``(mean (2,), cov (2, 2))``; ``source_hypotheses()`` -> the particle views the MI
    controller reads (eq. 10): ``(robot_positions (R, K, 2), robot_weights (R,),
    source_particles (R, S, 2), source_weights (R, S))``; ``stop_probability(radius)`` ->
    ``(K,)`` the probability that each robot is within ``radius`` (default
    ``config.stop_radius``) of the source, P_k = sum_i w^(i) sum_j w^(i,j)
    [||x_k^(i) - x0^(i,j)|| <= radius] over those hypotheses (``stop_rule="belief"``);
    ``health`` the recovery record.
    """

    config: SLASSConfig
    num_robots: int

    @property
    def health(self) -> FilterHealth: ...

    @property
    def robot_particles(self) -> np.ndarray: ...

    @property
    def robot_weights(self) -> np.ndarray: ...

    @property
    def source_particles(self) -> np.ndarray: ...

    @property
    def source_weights(self) -> np.ndarray: ...

    def predict(self, controls: ArrayLike) -> None: ...

    def update(self, source_ranges: ArrayLike, robot_ranges: ArrayLike | None = None) -> None: ...

    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]: ...

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]: ...

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...

    def stop_probability(self, radius: float | None = None) -> np.ndarray: ...


def normalised_log_weights(name: str, value: ArrayLike, shape: tuple) -> np.ndarray:
    """``value`` as log weights of ``shape`` whose last axis is normalised (its log-sum-exp 0,
    to 1e-9), none NaN or +inf (-inf is a zero weight); else ``ValueError`` naming ``name``:
    weights set by hand that do not sum to one would bias every estimate silently."""
    w = check_array(name, value, shape, finite=False)
    if np.isnan(w).any() or np.isposinf(w).any():
        raise ValueError(f"{name} must be log weights (no NaN or +inf)")
    top = w.max(axis=-1, keepdims=True)
    total = np.log(np.sum(np.exp(w - top), axis=-1)) + top[..., 0]
    if not np.all(np.abs(total) <= 1e-9):
        raise ValueError(f"{name} must be normalised (the weights along the last axis sum to 1); log-sums {total}")
    return w


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``."""
    v = a.view()
    v.flags.writeable = False
    return v


class ParticleBelief:
    """One env's particle belief: robot particles x^(i) (M_r, K, 2) with log weights, and R
    source sets of S particles, as a view of env ``i`` of a batched belief.

    ``ParticleBelief(config, rng, robot_starts=..., gate_sigma=...)`` makes a batch of one
    env of ``batched_class`` (construction of section II: every robot particle on the true
    starts, default ``config.robot_starts``; source particles i.i.d. uniform over
    ``config.area``; uniform weights) and shows its env 0. :meth:`view` shows env i of an
    existing batch (read-only when the batch has more than one env: advance the batch).
    :meth:`predict` is eq. (4)-(5) and the source jitter; :meth:`update` checks the
    ranges, weights (eq. 8-9, with the outlier gate) and resamples. Estimates are cached
    until the particles next change; returned arrays are fresh copies.
    """

    batched_class: ClassVar[type[BatchedParticleBelief]]

    def __init__(
        self,
        config: SLASSConfig,
        rng: np.random.Generator | int | None = None,
        *,
        robot_starts: ArrayLike | None = None,
        gate_sigma: float = 8.0,
    ):
        if not isinstance(config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig, got {type(config).__name__}")
        starts = None if robot_starts is None else check_array("robot_starts", robot_starts, (config.num_robots, 2))
        self._bind(self.batched_class(config, [as_rng(rng)], robot_starts=starts, gate_sigma=gate_sigma), 0)

    @classmethod
    def view(cls, batch: BatchedParticleBelief, index: int = 0, readonly: bool = False) -> Self:
        """Env ``index`` of ``batch`` as a single-env belief (no copy: it follows the batch).

        The view of one env of a batch of several (or any view made ``readonly``) changes
        nothing in it: its weights are read-only arrays, setting them or filtering raises
        ``RuntimeError``, and its ``rng`` and ``health`` are copies (draws from them do not
        move the env's stream)."""
        self = cls.__new__(cls)
        self._bind(batch, index)
        self._readonly = bool(readonly) or batch.num_envs != 1
        return self

    def _bind(self, batch: BatchedParticleBelief, index: int) -> None:
        if not 0 <= index < batch.num_envs:
            raise ValueError(f"index must be in [0, {batch.num_envs}), got {index!r}")
        self._batch, self._i = batch, int(index)
        self._readonly = False
        self.config = batch.config
        self.range_model = batch.range_model
        self.gate_sigma = batch.gate_sigma
        self.num_robots = batch.num_robots
        self.num_robot_particles = batch.num_robot_particles
        self.num_source_particles = batch.num_source_particles

    def _mutable(self) -> BatchedParticleBelief:
        if self._readonly or self._batch.num_envs != 1:
            raise RuntimeError(
                f"env {self._i} of a batch of {self._batch.num_envs} is a read-only view: advance the batch (the env)"
            )
        return self._batch

    # ----------------------------------------------------------------- state views
    def _shown(self, a: np.ndarray) -> np.ndarray:
        """``a`` as this view hands it out: a read-only view, or in a read-only view a read-only
        copy (a view's flag can be turned back on; a copy's only changes the copy)."""
        if self._readonly:
            a = np.array(a)
            a.flags.writeable = False
            return a
        return readonly(a)

    @property
    def rng(self) -> np.random.Generator:
        """The filter's generator (a copy in a read-only view: drawing from it changes nothing)."""
        rng = self._batch.rngs[self._i]
        return copy.deepcopy(rng) if self._readonly else rng

    @property
    def health(self) -> FilterHealth:
        """The recovery record (:class:`~slass_env.belief.health.FilterHealth`; a copy in a read-only view)."""
        record = self._batch.healths[self._i]
        if self._readonly:
            record = FilterHealth._view(record._table, record._row)
            record._detach()
        return record

    @property
    def robot_particles(self) -> np.ndarray:
        """(M_r, K, 2) joint hypotheses of the robot positions, read-only."""
        return self._shown(self._batch._robot_particles[self._i])

    @property
    def source_particles(self) -> np.ndarray:
        """(R, S, 2) source hypotheses, read-only."""
        return self._shown(self._batch.source_view(self._i))

    @property
    def log_robot_weights(self) -> np.ndarray:
        """log w^(i), (M_r,), normalised (a view of the batch's row; read-only in a read-only view)."""
        row = self._batch.log_robot_weights[self._i]
        return self._shown(row) if self._readonly else row

    @log_robot_weights.setter
    def log_robot_weights(self, value: ArrayLike) -> None:
        self._mutable()
        self._batch.log_robot_weights[self._i] = normalised_log_weights(
            "log_robot_weights", value, self._batch.log_robot_weights.shape[1:]
        )
        self._batch._estimates = {}

    @property
    def log_source_weights(self) -> np.ndarray:
        """log source weights (R, S), each row normalised (a view of the batch's rows; read-only in a
        read-only view)."""
        rows = self._batch.log_source_weights[self._i]
        return self._shown(rows) if self._readonly else rows

    @log_source_weights.setter
    def log_source_weights(self, value: ArrayLike) -> None:
        self._mutable()
        self._batch.log_source_weights[self._i] = normalised_log_weights(
            "log_source_weights", value, self._batch.log_source_weights.shape[1:]
        )
        self._batch._estimates = {}

    robot_weights = property(lambda self: np.exp(self.log_robot_weights), doc="normalised w^(i), (M_r,)")
    source_weights = property(lambda self: np.exp(self.log_source_weights), doc="normalised source weights (R, S)")

    # ----------------------------------------------------------------- filtering
    def predict(self, controls: ArrayLike) -> None:
        """Propagate the particles by the applied ``controls (K, 2)`` (eq. 4-5).

        Robot particles move by the motion model (a zero control means the robot stood
        still: no control error); source particles get the jitter N(0, sigma_s^2 I).
        """
        batch = self._mutable()
        batch._predict(check_controls(controls, self.num_robots)[None])

    def update(self, source_ranges: ArrayLike, robot_ranges: ArrayLike | None = None) -> None:
        """Weight by the ranges of one cycle (eq. 2, 8-9), normalise and resample.

        ``source_ranges (K,)``: source -> robot k; ``robot_ranges (K(K-1)/2,)``: pairs in
        the order (0,1), (0,2), ..., (1,2), ... (may be omitted for K = 1).
        """
        batch = self._mutable()
        z_src, z_rr = check_ranges(source_ranges, robot_ranges, self.num_robots)
        batch._update(z_src[None], z_rr[None])

    def _weight(self, z_src: np.ndarray, z_rr: np.ndarray) -> None:
        """The weight step of one cycle (gating included), without resampling."""
        self._mutable()._weight(np.asarray(z_src, dtype=float)[None], np.asarray(z_rr, dtype=float)[None])

    def _resample(self) -> None:
        """Resampling of both levels, as the config's ``resample_threshold`` says."""
        self._mutable()._resample()

    def source_hypotheses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The belief as the MI objective (eq. 10) reads it (see :class:`Belief`)."""
        raise NotImplementedError

    # ----------------------------------------------------------------- estimates
    def robot_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (K, 2) and covariance (K, 2, 2) of the robot positions."""
        mean, cov = self._batch.robot_estimates()
        return mean[self._i].copy(), cov[self._i].copy()

    def source_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Weighted mean (2,) and covariance (2, 2) of the source position."""
        mean, cov = self._batch.source_estimates()
        return mean[self._i].copy(), cov[self._i].copy()

    def stop_probability(self, radius: float | None = None) -> np.ndarray:
        """(K,) the probability that each robot is within ``radius`` (default
        ``config.stop_radius``) of the source (:meth:`BatchedParticleBelief.stop_probabilities`)."""
        return self._batch.stop_probabilities(radius)[self._i].copy()

    def robot_ess(self) -> float:
        """Effective sample size of the robot level."""
        return float(self._batch.robot_ess()[self._i])

    def source_ess(self) -> np.ndarray:
        """Effective sample size of each source set."""
        return self._batch.source_ess()[self._i]


__all__ = ["Belief", "FilterHealth", "ParticleBelief", "as_rng", "readonly"]
