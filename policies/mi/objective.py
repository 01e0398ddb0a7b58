"""Predicted mutual information of the paper's control objective (eq. 10-11), with its gradient.

Equation numbers refer to Xu, Zhang, Chen, "RF-Based Simultaneous Localization and
Source Seeking for Multi-Robot Systems" (summarised in ``docs/model.md``).

Objective
---------
For the robot particles ``x^(i)`` (already moved by the candidate controls, eq. 11) with
weights ``w^(i)`` and their source particles ``x0^(i,j)`` with weights ``w^(i,j)``,
eq. (10) is

    I = sum_i w^(i) I_i,        I_i = I(x0 ; z | robots = x^(i)),

where ``z`` is the K-vector of the next source->robot ranges. Given source particle j,
the ranges are independent Gaussians (eq. 1): ``z_k ~ N(alpha0 + alpha r_ijk, v_ijk)``,
``r_ijk = ||x^(i)_k - x0^(i,j)||``, ``v_ijk = max(r_ijk sigma_z2, variance_floor)``
(:meth:`slass_env.model.RangeModel.mean_variance`). So ``p_i(z) = sum_j w^(i,j) N_ij(z)`` is
a Gaussian mixture and

    I_i = H(p_i) - sum_j w^(i,j) H(z | j),     H(z | j) = 0.5 sum_k log(2 pi e v_ijk).

The source belief is discrete, so ``I_i`` is also the mutual information between the
particle index J and z, ``I_i = H(W_i) - E[H(J | z)]`` with ``H(W_i) = -sum_j w_ij log w_ij``
the entropy of the (duplicate-merged) particle weights. Written per component,

    I_i = H(W_i) - sum_j w_ij E_{z ~ N_ij}[ -log gamma_ij(z) ],
    gamma_ij(z) = w_ij N_ij(z) / p_i(z)     (the posterior responsibility of j).

This identity is exact; it is the same as ``H(p_i) - sum_j w_ij H(z|j)`` with the
Gaussian self-term ``E[-log N_ij]`` integrated in closed form, so only the bounded,
smooth quantity ``-log gamma`` (0 for a component that no other component overlaps)
is left to Monte Carlo. That removes most of the variance of plain Monte Carlo of ``H(p_i)``.

Monte Carlo scheme
------------------
Monte Carlo of the identity above with common random numbers (a fixed, stratified,
quasi-random table of standard-normal draws), on a deterministic, position-independent
subsample of the particles. Its knobs, the Monte Carlo options, are keyword options of
both public functions (:data:`DEFAULT_MC_OPTIONS`):

``n_robot`` (default 24): robot particles evaluated.
    If at most ``n_robot`` robot particles have positive weight, all are used with their
    exact weights. Otherwise ``n_robot`` systematic picks are made on the normalised
    weights (fixed offset 1/2, in the given particle order), each counting
    ``1/n_robot``; a particle picked several times (a heavy one) is evaluated once
    with the summed weight. The selection depends on the weights only, never on
    ``robot_positions``, so the estimate is a smooth function of the positions;
    unselected particles get a zero gradient. Exact duplicate robot particles (copies
    from resampling, with their whole source sets) are deliberately not merged by
    content, which would make the estimate jump when a perturbation separates two
    copies: the systematic picks already spread over the copies in proportion to their
    total weight, and each pick has its own table of draws.
``merge_duplicates`` (default True): source-particle merging.
    Within each selected robot particle, exact duplicate source particles (a resampled
    belief has many) are merged, their weights summed, and zero-weight ones dropped.
    This only saves work: the identity holds for any split of a component. All merged
    components enter the mixture density ``p_i`` (the inner sum is never truncated)
    and ``H(W_i)``. They are ordered along a Z-order curve on the row's bounding box.
``n_outer`` (default 48): components carrying sample points, per robot particle.
    With more merged components than ``n_outer``, ``n_outer`` systematic picks on the
    merged weights along the Z-order (stratified in 2-D; fixed offset 1/2) each count
    ``1/n_outer``. With ``c <= n_outer`` components, every one is used with its exact
    weight and gets ``n_outer // c`` times the draws.
``n_draws`` (default 2, even): draws per pick.
    Points ``z = mean + sqrt(var) * eps`` (reparameterised, so the gradient flows through
    them), ``eps`` in antithetic pairs ``(+eps, -eps)``. The table of ``eps`` of each
    robot slot (its rank in the selection) is fixed: stratified radii (conditional means
    of the chi_K distribution in equal-probability strata, in van der Corput order),
    Halton directions, whitened to unit second moments, rotated per slot by offsets from
    ``numpy.random.default_rng([seed, slot])`` (``seed`` default 0). Same inputs, same
    bits; distinct slots have distinct tables, so their small quadrature errors average
    out over the robot particles.
``chunk_elements`` (default 2**20): memory bound of the numpy reference.
    The readable numpy evaluation (``backend="numpy"``, :func:`policies.mi.mixture.row_terms`)
    forms the log-sum-exp over the mixture and its derivatives by batched matrix products
    on at most ``chunk_elements`` (point, component) pairs at a time (chunks of robot
    particles, and of points within one if needed). The default fused numba kernel
    (:mod:`policies.mi.kernel`) streams the points and needs O(K M_s) memory per robot
    particle whatever the option. The K-fold pairwise terms (e.g. 300 x 300 x 300 x 3 at
    K = 3) are never materialised.

Cost is linear in ``n_robot * n_outer * n_draws`` times the number of merged source
components (plus O(n_robot M_s K) for the components). The value is computed in float64;
log-sum-exp terms below exp(-700) (~1e-304 of the largest) are clipped.

The gradient is analytic: the exact derivative of the returned estimate (points included),
so it matches central finite differences of :func:`mutual_information` to round-off (about
1e-7 relative). The only non-smooth points are the model's own (the variance floor, a
robot exactly on a source particle).

The sample design (robot particles, merged components, points and draws) depends on the
weights and source particles only: :class:`MutualInformationObjective` builds it once and
evaluates eq. (10) at any robot positions, bit for bit what the two functions return
(they build a one-use objective). The controller's ascent (eq. 11) evaluates one belief
at several controls this way.

Accuracy and cost at the defaults, measured (``tests/test_mutual_information.py``,
``slass_lab/benchmarks/bench_mi.py``) against brute-force Monte Carlo (1e5 samples, plain
definition) on broad (uniform), concentrated and multimodal beliefs, close, spread and
near-source robot layouts, with and without resampling duplicates, at the paper's
particle counts (30, 30) K = 1, (100, 100) K = 2, (300, 300) K = 3: every error is below
half the tolerance max(5 %, 0.05 nats), RMS about 0.015-0.02 nats. On this 2-core
machine one value-and-gradient evaluation of a prepared objective takes about 0.2,
0.3-0.9 and 0.7-2.4 ms at K = 1, 2, 3 (the value alone about two thirds of that, the
numpy reference 3-4 times as long); a one-shot call, the design included, about 0.45,
0.7-1.4 and 1.5-3.3 ms; a call peaks below 1 MB. The first call of a
process loads the compiled kernels from numba's cache (or compiles them, a few seconds,
once per machine) and builds the ``n_robot`` tables of draws (~0.4 ms each). For
comparison the zeroth-order Taylor form (log p at the component means) under-estimates
by 20-45 % on broad and multimodal beliefs at K = 3 and goes negative on concentrated ones.

Code: :mod:`policies.mi.selection` chooses the robot particles, merged source components
and outer picks (the :class:`~policies.mi.selection.Design`); :mod:`policies.mi.draws`
builds the tables of ``eps``; :mod:`policies.mi.kernel` evaluates the log-sum-exp over the
mixture and its derivatives in one fused numba pass, :mod:`policies.mi.mixture` the same
with numpy (the readable reference). This module checks the arguments, holds the design
and sums eq. (10).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slass_env.model.range_model import RangeModel

from .kernel import row_terms_numba
from .mixture import row_terms
from .selection import Design, sample_design

__all__ = [
    "DEFAULT_MC_OPTIONS",
    "DEFAULT_RANGE_MODEL",
    "MutualInformationObjective",
    "check_mc_options",
    "mutual_information",
    "mutual_information_and_gradient",
]

#: The paper's range model (eq. 1), ``RangeModel()``: the default of both public functions.
DEFAULT_RANGE_MODEL = RangeModel()

DEFAULT_MC_OPTIONS: dict[str, Any] = {
    "n_robot": 24,
    "n_outer": 48,
    "n_draws": 2,
    "seed": 0,
    "chunk_elements": 2**20,
    "merge_duplicates": True,
}

#: The evaluations of the design rows: the fused numba kernel, and its readable numpy reference.
BACKENDS = {"numba": row_terms_numba, "numpy": row_terms}

# --------------------------------------------------------------------------- helpers


def _positions(robot_positions: Any, m_r: int | None = None) -> np.ndarray:
    x = np.asarray(robot_positions, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 2 or x.shape[0] < 1 or x.shape[1] < 1 or x.shape[0] != (m_r or x.shape[0]):
        want = "(M_r, K, 2)" if m_r is None else f"({m_r}, K, 2)"
        raise ValueError(f"robot_positions must have shape {want}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("robot_positions must be finite")
    return x


def _belief(
    robot_weights: Any,
    source_particles: Any,
    source_weights: Any,
    range_model: Any,
    check_values: bool = True,
    log_source_weights: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arrays as float64, after checking shapes and (``check_values``) finiteness, signs and non-zero weights.

    With ``log_source_weights`` the source weights are their logs (checked as such:
    ``exp`` of them must pass the checks). The range model checks its own numbers
    (:class:`~slass_env.model.RangeModel`).
    """
    if not isinstance(range_model, RangeModel):
        raise TypeError(f"range_model must be a slass_env.model.RangeModel, got {type(range_model).__name__}")
    w = np.asarray(robot_weights, dtype=np.float64)
    s = np.asarray(source_particles, dtype=np.float64)
    ws = np.asarray(source_weights, dtype=np.float64)
    if w.ndim != 1 or w.shape[0] < 1:
        raise ValueError(f"robot_weights must have shape (M_r,), got {w.shape}")
    m_r = w.shape[0]
    if s.ndim != 3 or s.shape[0] != m_r or s.shape[2] != 2 or s.shape[1] < 1:
        raise ValueError(f"source_particles must have shape ({m_r}, M_s, 2), got {s.shape}")
    if ws.shape != s.shape[:2]:
        raise ValueError(f"source_weights must have shape {s.shape[:2]}, got {ws.shape}")
    if not check_values:
        return w, s, ws
    if log_source_weights:  # exp(log w) is finite and non-negative iff log w is not NaN nor +inf
        if np.any(np.isnan(ws)) or np.any(ws == np.inf):
            raise ValueError("source_weights (log) must be finite or -inf")
    for name, arr in (("robot_weights", w), ("source_particles", s), ("source_weights", ws)):
        if not (log_source_weights and name == "source_weights") and not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if np.any(w < 0):
        raise ValueError("robot_weights must be non-negative")
    if not log_source_weights and np.any(ws < 0):
        raise ValueError("source_weights must be non-negative")
    if not w.sum() > 0:
        raise ValueError("robot_weights are all zero")
    row_positive = np.any(ws > -np.inf, axis=1) if log_source_weights else ws.sum(axis=1) > 0
    if np.any((w > 0) & ~row_positive):
        raise ValueError("source_weights are all zero for a robot particle of positive weight")
    return w, s, ws


def check_mc_options(mc_options: dict[str, Any]) -> dict[str, Any]:
    """The Monte Carlo options merged over :data:`DEFAULT_MC_OPTIONS`, validated.

    Raises:
        ValueError: naming an unknown option, or an option of the wrong type or range.
    """
    unknown = set(mc_options) - set(DEFAULT_MC_OPTIONS)
    if unknown:
        raise ValueError(f"unknown Monte Carlo option(s) {sorted(unknown)}; known: {sorted(DEFAULT_MC_OPTIONS)}")
    opts = {**DEFAULT_MC_OPTIONS, **mc_options}
    for name in ("n_robot", "n_outer", "n_draws", "chunk_elements", "seed"):
        value = opts[name]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        if int(value) < (0 if name == "seed" else 1):
            raise ValueError(f"{name} must be >= {0 if name == 'seed' else 1}, got {value}")
    if int(opts["n_draws"]) % 2:
        raise ValueError(f"n_draws must be even (antithetic pairs), got {opts['n_draws']}")
    if not isinstance(opts["merge_duplicates"], (bool, np.bool_)):
        raise ValueError(f"merge_duplicates must be a bool, got {opts['merge_duplicates']!r}")
    return opts


# --------------------------------------------------------------------------- public


class MutualInformationObjective:
    """Eq. (10) as a function of the robot positions, for one belief: the controller's objective (eq. 11).

    The Monte Carlo sample design (robot particles, merged source components, sample
    points and their draws; :func:`policies.mi.selection.sample_design`) depends on the
    weights and source particles only. It is built once, at the first evaluation (for
    that call's K), and reused by every later one, so an optimiser over the controls pays
    only for the evaluation itself. ``objective.value(x)`` equals
    ``mutual_information(x, robot_weights, source_particles, source_weights, ...)`` bit
    for bit, and likewise for :meth:`value_and_gradient`.

    Args:
        robot_weights, source_particles, source_weights, range_model, **mc_options: as in
            :func:`mutual_information`.
        backend: ``"numba"`` (default), the fused kernel :mod:`policies.mi.kernel`, or
            ``"numpy"``, its readable reference (:func:`policies.mi.mixture.row_terms`);
            they agree to round-off (about 1e-13 relative).
        check_values: with False, only the shapes are checked, not the values (finite,
            non-negative, non-zero sums), which saves a pass over the particles; for a
            caller that knows its belief valid, like the controller on its own filter.
            Invalid values then give a NaN or meaningless result instead of an error.
        log_source_weights: with True, ``source_weights`` are the logs of the source
            weights (-inf for a zero weight), as a filter stores them; only the rows of
            the robot particles the design selects are exponentiated (``exp`` of the whole
            (M_r, M_s) array is about 0.5 ms at K = 3, M_r = M_s = 300). The result is bit
            for bit that of ``source_weights=np.exp(log_weights)``.
    """

    def __init__(
        self,
        robot_weights: np.ndarray,
        source_particles: np.ndarray,
        source_weights: np.ndarray,
        *,
        range_model: RangeModel = DEFAULT_RANGE_MODEL,
        backend: str = "numba",
        check_values: bool = True,
        log_source_weights: bool = False,
        **mc_options: Any,
    ):
        self._w, self._s, self._ws = _belief(
            robot_weights, source_particles, source_weights, range_model, check_values, bool(log_source_weights)
        )
        self._log_ws = bool(log_source_weights)
        self._opts = check_mc_options(mc_options)
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {backend!r}")
        self._rows = BACKENDS[backend]
        self.range_model = range_model
        self._designs: dict[int, Design] = {}

    def design(self, k: int) -> Design:
        """The sample design for ``k`` robots (built on first use)."""
        if k not in self._designs:
            o = self._opts
            self._designs[k] = sample_design(
                self._w, self._s, self._ws, k, int(o["n_robot"]), int(o["n_outer"]), int(o["n_draws"]),
                int(o["seed"]), bool(o["merge_duplicates"]), log_weights=self._log_ws,
            )  # fmt: skip
        return self._designs[k]

    def _evaluate(self, robot_positions: Any, want_grad: bool) -> tuple[float, np.ndarray | None]:
        x = _positions(robot_positions, self._w.shape[0])
        d = self.design(x.shape[1])
        values, g = self._rows(x[d.idx], d, self.range_model, want_grad, int(self._opts["chunk_elements"]))
        total = float(np.dot(d.weight, values))
        if not want_grad:
            return total, None
        grad = np.zeros_like(x)
        grad[d.idx] = d.weight[:, None, None] * g
        return total, grad

    def control_terms(
        self, robot_particles: np.ndarray, controls: np.ndarray, want_grad: bool = True
    ) -> tuple[float, np.ndarray | None]:
        """Eq. (10) after the controls ``c (K, 2)`` move every robot particle (eq. 11), and dI/dc (K, 2).

        The same numbers as ``value_and_gradient(robot_particles + c)``, with the gradient
        summed over the particles (``grad.sum(axis=0)``; None without ``want_grad``), but
        only the design's particles are moved and no (M_r, K, 2) gradient is formed: the
        controller's objective (:class:`policies.mi.MIGradientPolicy`). The arguments are
        trusted (the caller's own belief and finite controls): only their shapes are used.
        """
        d = self.design(controls.shape[0])
        x = robot_particles[d.idx] + controls[None]
        values, g = self._rows(x, d, self.range_model, want_grad, int(self._opts["chunk_elements"]))
        total = float(np.dot(d.weight, values))
        if not want_grad:
            return total, None
        # the rows in particle order, as the sum over the full array adds them (its other rows are zeros)
        return total, np.sum(d.weight[:, None, None] * g, axis=0)

    def value(self, robot_positions: np.ndarray) -> float:
        """Eq. (10) at ``robot_positions (M_r, K, 2)``, as :func:`mutual_information`."""
        return self._evaluate(robot_positions, False)[0]

    def value_and_gradient(self, robot_positions: np.ndarray) -> tuple[float, np.ndarray]:
        """Eq. (10) and its gradient, as :func:`mutual_information_and_gradient`."""
        value, grad = self._evaluate(robot_positions, True)
        assert grad is not None
        return value, grad


def _objective(robot_positions, robot_weights, source_particles, source_weights, range_model, mc_options):
    x = _positions(robot_positions)
    if np.shape(robot_weights) != (x.shape[0],):
        raise ValueError(f"robot_weights must have shape ({x.shape[0]},), got {np.shape(robot_weights)}")
    return x, MutualInformationObjective(
        robot_weights, source_particles, source_weights, range_model=range_model, **mc_options
    )


def mutual_information(
    robot_positions: np.ndarray,
    robot_weights: np.ndarray,
    source_particles: np.ndarray,
    source_weights: np.ndarray,
    *,
    range_model: RangeModel = DEFAULT_RANGE_MODEL,
    **mc_options: Any,
) -> float:
    """Predicted mutual information (eq. 10) between the source and the next K source ranges, in nats.

    Args:
        robot_positions: (M_r, K, 2) predicted robot positions x^(i) + c (eq. 11), one
            joint hypothesis per robot particle.
        robot_weights: (M_r,) non-negative robot particle weights w^(i) (normalised here).
        source_particles: (M_r, M_s, 2) source particles x0^(i,j) of each robot particle.
        source_weights: (M_r, M_s) non-negative source weights w^(i,j) (normalised per row).
        range_model: the range model of eq. (1) (:class:`slass_env.model.RangeModel`; the
            default is the paper's, a config's is :attr:`slass_env.SLASSConfig.range_model`).
        **mc_options: ``n_robot``, ``n_outer``, ``n_draws``, ``seed``,
            ``chunk_elements``, ``merge_duplicates``; see the module docstring and
            :data:`DEFAULT_MC_OPTIONS`.

    Returns:
        The estimate of ``sum_i w^(i) [H(p_i(z)) - sum_j w^(i,j) H(z | j)]``, a
        deterministic function of the inputs. To evaluate one belief at many positions,
        build a :class:`MutualInformationObjective` once.

    Raises:
        ValueError: naming the argument, on a shape mismatch, non-finite or negative
            values, all-zero weights (``source_weights``: of a robot particle of positive
            weight), or a bad option value.
        TypeError: on an unknown Monte Carlo option, or a ``range_model`` that is not a
            :class:`~slass_env.model.RangeModel`.
    """
    x, objective = _objective(robot_positions, robot_weights, source_particles, source_weights, range_model, mc_options)
    return objective.value(x)


def mutual_information_and_gradient(
    robot_positions: np.ndarray,
    robot_weights: np.ndarray,
    source_particles: np.ndarray,
    source_weights: np.ndarray,
    *,
    range_model: RangeModel = DEFAULT_RANGE_MODEL,
    **mc_options: Any,
) -> tuple[float, np.ndarray]:
    """Eq. (10) as in :func:`mutual_information` and its analytic gradient.

    Returns:
        ``(I, grad)`` with ``grad`` (M_r, K, 2) = dI / d robot_positions, the exact
        derivative of the returned estimate (the sample points are reparameterised, so
        it agrees with finite differences of :func:`mutual_information`). Robot
        particles the Monte Carlo subsample did not select have zero gradient. For controls ``c``
        applied to every robot particle (eq. 11), ``dI/dc_k = grad[:, k].sum(axis=0)``.
    """
    x, objective = _objective(robot_positions, robot_weights, source_particles, source_weights, range_model, mc_options)
    return objective.value_and_gradient(x)
