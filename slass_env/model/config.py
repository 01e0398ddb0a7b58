"""`SLASSConfig`: every quantity of the paper's model as a named, validated field.

Defaults are the paper's section IV values (``docs/model.md`` lists each with its source).
Invalid values raise ``ValueError`` naming the field, in the constructor. Validation is
split by group: the model (:func:`_validate_model`), the task (:func:`_validate_task`),
the belief (:func:`_validate_belief`) and the rewards (:func:`_validate_rewards`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .range_model import RangeModel
from .scenario import (
    MAX_LENGTH,
    RANDOM,
    check_area,
    check_random_source_feasible,
    check_source,
    check_starts,
    check_starts_clear_of_source,
    default_starts,
    default_stop_radius,
    slot_slack,
)

#: The paper's particle counts (M_r, M_s) for K = 1, 2, 3 (section IV).
PAPER_PARTICLES: dict[int, tuple[int, int]] = {1: (30, 30), 2: (100, 100), 3: (300, 300)}

#: Names of the registered beliefs; :func:`slass_env.belief.register_belief` adds to it, so
#: a config naming an unknown belief is refused when it is made.
BELIEF_NAMES: set[str] = set()

#: Largest M_r x M_s accepted (8 bytes x 2 coordinates each: 1.6 GB of source particles).
MAX_PARTICLES = 10**8

#: Largest team accepted.
MAX_ROBOTS = 1000

#: (M_r, M_s) for teams larger than the paper's.
LARGE_TEAM_PARTICLES: tuple[int, int] = (300, 300)


def default_particles(num_robots: int) -> tuple[int, int]:
    """(M_r, M_s): the paper's preset for K = 1, 2, 3; (300, 300) for K > 3.

    The one place where the "paper preset for K <= 3" is decided: ``SLASSConfig(num_robots=K)``
    and :meth:`SLASSConfig.paper` both read it.
    """
    return PAPER_PARTICLES.get(num_robots, LARGE_TEAM_PARTICLES)


class UnknownFieldError(TypeError, ValueError):
    """An unknown keyword argument where :class:`SLASSConfig` fields are expected.

    A ``TypeError`` in Python's words ("got an unexpected keyword argument 'name'"), which
    libraries that probe a constructor's keywords (TorchRL's ``GymEnv`` passes ``frameskip``)
    rely on; also a ``ValueError``, which this package used before 0.3, so existing
    ``except ValueError`` handlers keep working. The message lists the known fields."""

    @classmethod
    def of(cls, unknown: list[str], known: tuple[str, ...]) -> UnknownFieldError:
        """The error for the ``unknown`` names (the first in Python's words), listing ``known``."""
        also = f" (and {', '.join(repr(u) for u in unknown[1:])})" if len(unknown) > 1 else ""
        return cls(f"SLASSConfig got an unexpected keyword argument {unknown[0]!r}{also}; known fields: {list(known)}")


@dataclass(frozen=True)
class SLASSConfig:
    """The SLASS model and episode parameters (paper section IV defaults).

    Model (the world, eq. 1-5)
        num_robots: K, number of robots (paper: 1, 2, 3).
        robot_starts: true start positions, K pairs (m). ``None``: :func:`default_starts`.
        source_position: true source position (m), paper (100, 100); or ``"random"``:
            drawn at every reset from the reset seed, uniform over ``area``, at least
            ``source_min_distance`` from every start.
        area: explored area ``(x_min, y_min, x_max, y_max)`` (m); the source prior is
            uniform on it. Paper [0,150] x [0,150].
        alpha0, alpha, sigma_z2: range model z ~ N(alpha0 + alpha r, r sigma_z^2) (eq. 1).
        range_variance_floor: floor of the range variance (m^2) where r -> 0 (eq. 1 is
            singular there); 0.01 m^2, the variance of a 0.1 m range.
        sigma_c2: control error variance per axis (eq. 4); E||n||^2 = 2 sigma_c2 = 0.05.
        step_length: ||c|| (m per cycle), 1.
        nlos_probability: p, beyond the paper: each measured range (source -> robot and
            robot <-> robot) is, independently with probability p, a non-line-of-sight
            (NLOS) range, biased by +U(0, ``nlos_bias_max``) m on top of eq. (1). 0 (the
            default) is the paper's model, with the very random numbers of it; p > 0
            draws the NLOS variates from a child generator of each episode's
            measurement generator, so the Gaussian noise is the same for every p.
        nlos_bias_max: b, the largest NLOS bias (m), 30; ``nlos_bias_max=0`` draws the
            NLOS variates but biases nothing.
        decentralised: beyond the paper: every robot keeps its own RBPF, updated from the
            ranges it takes part in and the messages it hears (``docs/decentralised.md``,
            :mod:`slass_env.belief.decentralised`); False (default): the paper's one central
            filter. Needs ``belief="rbpf"``.
        communication_radius: with ``decentralised``, a robot hears the messages of the
            robots within this distance (m, true positions); ``None`` (default): everyone.
        message_dropout: with ``decentralised``, each message is lost independently with
            this probability, in [0, 1); 0.

    Task (the episode)
        stop_radius: a robot this close to the source stops moving (m). ``None``:
            :func:`slass_env.model.scenario.default_stop_radius`, the paper's 5 m up to
            K = 6 (with d_min = 4), the smallest radius whose stop ring holds K robots
            d_min + 0.5 m apart for larger teams (K = 7: 5.69, 8: 6.38, 10: 7.78 m);
            with ``separation="chance"`` d_min + 1 m apart (K = 6: 5.5, 7: 6.26, 10: 8.59 m).
        d_min: minimum tolerated distance between two robots (eq. 12), 4 m.
        max_cycles: episode length limit, 500 control cycles.
        source_min_distance: with ``source_position="random"``, the least distance (m)
            between the drawn source and every start; 20 m.
        agent_observation: the per-robot observation (PettingZoo agents and the
            shared-parameter training route; the centralised one does not change):
            ``"indexed"`` (default: the other robots in index order, its size grows with
            K) or ``"neighbours"`` (the nearest ``MAX_NEIGHBOURS = 4`` others by estimated
            distance, padded, one size for every K: one policy for teams of any size).
        stop_rule: when a robot stops, for good (it keeps measuring). ``"true"`` (the
            default, the paper's rule, bit for bit): when its true distance to the source
            is at most ``stop_radius``. ``"belief"`` (beyond the paper): when the belief's
            probability that it is within ``stop_radius`` of the source,
            P_k = sum_i w^(i) sum_j w^(i,j) [||x_k^(i) - x0^(i,j)|| <= stop_radius]
            (:meth:`~slass_env.belief.Belief.stop_probability`), is at least
            ``stop_confidence``, evaluated after each cycle's filter update (not the
            reset's: an episode has at least one cycle). The episode ends when every robot
            has stopped; its success stays the truth's (every robot within
            ``stop_radius`` of the true source at the end): a robot the belief stopped
            outside the radius makes the episode a failure, and ends it once all stopped.
        stop_confidence: the confidence of ``stop_rule="belief"``, in (0, 1); 0.9.
        separation: how eq. (12)'s d_min is kept. ``"paper"`` (the default, bit for bit the
            paper's): each policy plans on the estimated positions (MI's projection, with its
            1 m margin between moving robots); the env applies the controls as they come.
            ``"chance"`` (beyond the paper): the env's safety filter
            (:mod:`slass_env.task.safety`) changes any policy's controls so that for every
            pair, stopped robots included, P(true distance < d_min after the move) <=
            ``separation_risk``, taken from the robot belief's particles (decentralised:
            each robot's own belief); ``info["safety_*"]`` report what it changed.
        separation_risk: delta of ``separation="chance"``, in (0, 1); 0.01.
        separation_margin: metres added to d_min in the chance constraint's risk (>= 0;
            0.5): the RBPF's robot particles are narrower than their true error (on
            development seeds its 1 % lower quantile of a pair's distance was missed on
            6-8 % of the samples; with 0.5 m, on 0.2-0.3 %; ``docs/study-safety.md``).

    Belief (eq. 6-9)
        num_robot_particles: M_r; ``None`` follows the paper's preset for ``num_robots``.
        num_source_particles: M_s per robot particle; ``None`` as above.
        belief: ``"rbpf"`` (the paper's filter, eq. 6-9) or ``"two_stage"`` (the
            benchmark's robot filter followed by a source filter); any name registered
            with :func:`slass_env.belief.register_belief`.
        two_stage_budget: the source particles of the two-stage belief: ``"total"``
            (default: M_r x M_s in its one source set, as many as the RBPF holds in all)
            or ``"per_hypothesis"`` (M_s, the RBPF's budget per robot hypothesis), so the
            paper's Fig. 2b ordering can be tested both ways.
        sigma_s2: source-particle jitter variance per axis (section IV), 0.1.
        resample_threshold: resample a level when its effective sample size falls below
            this fraction of its particle count; 1.0 (the default) resamples both levels
            on every cycle, as the paper does.
        likelihood: the range likelihood both particle filters weight with. ``"gaussian"``
            (the default): the paper's eq. (1), N(z; alpha0 + alpha r, var(r)).
            ``"robust"``: a Gaussian / NLOS-outlier mixture, for ranges that may carry a
            positive bias (see ``nlos_probability``)::

                p(z | r) = (1 - eps) N(z; m, v) + eps q(z - m),
                q(e) = (Phi(e / sqrt(v)) - Phi((e - B) / sqrt(v))) / B,

            m = alpha0 + alpha r, v = var(r) (eq. 1 with its floor), Phi the standard
            normal CDF: q is the density of the eq. (1) noise plus a bias uniform on
            [0, B] (the NLOS model above, exactly, when eps = p and B = b). The MI
            controller's objective keeps the Gaussian eq. (1) either way.
        robust_outlier_weight: eps of ``"robust"``, in [0, 1); 0.1.
        robust_outlier_range: B of ``"robust"`` (m), > 0; 30.
        source_recovery: beyond the paper, off by default (``False`` is the paper's filter,
            bit for bit, with the very random numbers of it). ``True``: before each
            update the filter checks the cycle's source ranges against its prior belief,
            and when they disagree for ``recovery_patience`` cycles in a row it re-injects
            source particles where the ranges put the source. The check: with the robot
            estimates x_k, Sigma_k and the source estimate s, Sigma_s (weighted means and
            covariances), r_k = ||s - x_k||, g_k = (s - x_k) / r_k, the innovation
            e_k = z_k - (alpha0 + alpha r_k) and its variance
            S_k = var(r_k) + alpha^2 g_k^T (Sigma_s + Sigma_k) g_k (var of eq. 1 with its
            floor), the statistic is d = mean_k e_k^2 / S_k over the source ranges that
            pass the outlier gate; the cycle is inconsistent when d > ``recovery_threshold``.
            The re-injection: points are drawn from the ranges' posterior of the source
            under a uniform prior on ``area`` (a ring around the robot estimate with the
            shortest range, radius (z - alpha0) / alpha plus Gaussian noise, candidates
            outside the area dropped, the rest weighted by the other robots' range
            likelihoods and resampled); in every source set, the
            ``round(recovery_fraction * S)`` lowest-weighted particles (at least one) are
            replaced by such points, which together get the weight share they replace
            (the others are rescaled to the rest), and the cycle's update then weights
            them as usual. Draws come from the filter's generator, only when it fires;
            ``info["filter"]["recoveries"]`` counts the firings.
        recovery_threshold: the threshold on d (a mean of squared standardised
            innovations, ~1 for a consistent belief), > 0; 9 (three standard deviations).
        recovery_patience: consecutive inconsistent cycles that fire the re-injection
            (the count restarts after it fires), integer >= 1; 5.
        recovery_fraction: share of each source set re-injected, in (0, 1]; 0.2.

    Reward (see the environments' docstrings)
        reward_progress: weight of the decrease of the mean distance to the source (per m).
        reward_success: bonus when the episode succeeds (every robot has stopped, within
            ``stop_radius`` of the true source).
        reward_separation: penalty per robot pair closer than ``d_min`` on a cycle.
        reward_time: penalty per cycle while the episode runs.
        reward_estimate: weight of the decrease of the true error of the belief's source
            estimate (per m; 0: no such term, the default). A shaping term for training
            agents that move so as to localise the source, as MI does (its information
            gain) rather than only toward the current estimate.
    """

    # model
    num_robots: int = 2
    # None: resolved by __post_init__ (the default starts, the stop radius, the particle preset);
    # a built config always holds the value, hence the annotation without None
    robot_starts: tuple[tuple[float, float], ...] = None  # type: ignore[assignment]
    source_position: tuple[float, float] | str = (100.0, 100.0)
    area: tuple[float, float, float, float] = (0.0, 0.0, 150.0, 150.0)
    alpha0: float = 0.0
    alpha: float = 1.0
    sigma_z2: float = 0.1
    range_variance_floor: float = 0.01
    sigma_c2: float = 0.025
    step_length: float = 1.0
    nlos_probability: float = 0.0
    nlos_bias_max: float = 30.0
    decentralised: bool = False
    communication_radius: float | None = None
    message_dropout: float = 0.0
    # task
    stop_radius: float = None  # type: ignore[assignment]  # None: resolved by __post_init__
    d_min: float = 4.0
    max_cycles: int = 500
    source_min_distance: float = 20.0
    agent_observation: str = "indexed"
    stop_rule: str = "true"
    stop_confidence: float = 0.9
    separation: str = "paper"
    separation_risk: float = 0.01
    separation_margin: float = 0.5
    # belief
    num_robot_particles: int = None  # type: ignore[assignment]  # None: resolved by __post_init__
    num_source_particles: int = None  # type: ignore[assignment]  # None: resolved by __post_init__
    belief: str = "rbpf"
    two_stage_budget: str = "total"
    sigma_s2: float = 0.1
    resample_threshold: float = 1.0
    likelihood: str = "gaussian"
    robust_outlier_weight: float = 0.1
    robust_outlier_range: float = 30.0
    source_recovery: bool = False
    recovery_threshold: float = 9.0
    recovery_patience: int = 5
    recovery_fraction: float = 0.2
    # rewards
    reward_progress: float = 1.0
    reward_success: float = 10.0
    reward_separation: float = 0.0
    reward_time: float = 0.0
    reward_estimate: float = 0.0

    def __post_init__(self) -> None:
        _validate_model(self)
        _validate_task(self)
        _validate_belief(self)
        _validate_rewards(self)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(cls, num_robots: int = 2, **overrides: Any) -> SLASSConfig:
        """The paper's preset for K = 1, 2, 3 (particle counts 30x30, 100x100, 300x300)."""
        if num_robots not in PAPER_PARTICLES:
            raise ValueError(f"num_robots: the paper's presets are K = 1, 2, 3, got {num_robots!r}")
        return cls.from_kwargs(num_robots=num_robots, **overrides)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> SLASSConfig:
        """Build from keyword arguments, rejecting unknown names with :class:`UnknownFieldError`
        (a ``TypeError``, as Python's own for an unexpected keyword argument)."""
        names = cls.field_names()
        unknown = [name for name in kwargs if name not in names]
        if unknown:
            raise UnknownFieldError.of(unknown, names)
        return cls(**kwargs)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: Any) -> SLASSConfig:
        """A copy with some fields changed (validated again).

        Fields that were derived from ``num_robots`` (the default starts, the particle
        preset and the stop radius, which also follows ``d_min`` and ``step_length``)
        follow a change of ``num_robots`` unless they are changed too.
        """
        fields = self.to_dict()
        k_new = changes.get("num_robots", self.num_robots)
        derived: dict[str, Any] = {}
        if k_new != self.num_robots:
            derived["robot_starts"] = tuple(default_starts(self.num_robots))
            derived["num_robot_particles"], derived["num_source_particles"] = default_particles(self.num_robots)
        if k_new != self.num_robots or any(name in changes for name in ("d_min", "step_length", "separation")):
            derived["stop_radius"] = default_stop_radius(
                self.num_robots, self.d_min, self.step_length, slot_slack(self.separation)
            )
        for name, value in derived.items():
            if name not in changes and getattr(self, name) == value:
                fields[name] = None
        return type(self).from_kwargs(**{**fields, **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict of the fields (JSON-serialisable)."""
        out = {}
        for name in self.field_names():
            v = getattr(self, name)
            if isinstance(v, tuple):
                v = [list(x) if isinstance(x, tuple) else x for x in v]
            out[name] = v
        return out

    # ------------------------------------------------------------------ derived values
    @property
    def random_source(self) -> bool:
        """True when the source is drawn at every reset (``source_position="random"``)."""
        return self.source_position == RANDOM

    @property
    def range_model(self) -> RangeModel:
        """The range model of eq. (1) as one value object."""
        return RangeModel(self.alpha0, self.alpha, self.sigma_z2, self.range_variance_floor)

    @property
    def starts_array(self) -> np.ndarray:
        """Robot starts as a new (K, 2) float array."""
        return np.array(self.robot_starts, dtype=float)

    @property
    def source_array(self) -> np.ndarray:
        """The fixed source position as a new (2,) float array (``ValueError`` for a random one)."""
        if self.random_source:
            raise ValueError("source_position is 'random': the source is drawn at reset (see Scenario)")
        return np.array(self.source_position, dtype=float)

    @property
    def area_diagonal(self) -> float:
        x0, y0, x1, y1 = self.area
        return float(math.hypot(x1 - x0, y1 - y0))


# ---------------------------------------------------------------------- validation


#: The per-robot observation layouts (:mod:`slass_env.task.observation`).
AGENT_OBSERVATIONS = ("indexed", "neighbours")

#: The stop rules (``SLASSConfig.stop_rule``): the true distance (the paper's), or the belief's.
STOP_RULES = ("true", "belief")

#: How eq. (12)'s d_min is kept (``SLASSConfig.separation``): planned on the estimates, or a chance constraint.
SEPARATIONS = ("paper", "chance")

#: The two-stage belief's source budgets.
TWO_STAGE_BUDGETS = ("total", "per_hypothesis")

#: The filters' range likelihoods (:mod:`slass_env.belief.likelihood`).
LIKELIHOODS = ("gaussian", "robust")


def _set(cfg: SLASSConfig, name: str, value: Any) -> None:
    object.__setattr__(cfg, name, value)


def _count(cfg: SLASSConfig, name: str, minimum: int = 1, allow_none: bool = False) -> None:
    v = getattr(cfg, name)
    if v is None and allow_none:
        return
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        extra = " (or None for the paper's preset)" if allow_none else ""
        raise ValueError(f"{name} must be an integer >= {minimum}{extra}, got {v!r}")
    _set(cfg, name, int(v))


def _number(
    cfg: SLASSConfig, name: str, low: float | None = None, strict: bool = False, high: float = MAX_LENGTH
) -> None:
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    v = float(v)
    if low is not None and (v <= low if strict else v < low):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {low:g}, got {v!r}")
    if abs(v) > high:
        raise ValueError(f"{name} must be at most {high:g} in magnitude (larger values overflow), got {v!r}")
    _set(cfg, name, v)


def _validate_model(cfg: SLASSConfig) -> None:
    """num_robots, the geometry (area, starts, source), the range and motion models, NLOS faults."""
    _count(cfg, "num_robots")
    if cfg.num_robots > MAX_ROBOTS:
        raise ValueError(f"num_robots must be at most {MAX_ROBOTS}, got {cfg.num_robots}")
    for name in ("alpha0", "sigma_c2"):
        _number(cfg, name, low=0.0 if name == "sigma_c2" else None)
    for name in ("alpha", "sigma_z2", "range_variance_floor", "step_length"):
        _number(cfg, name, low=0.0, strict=True)
    if cfg.alpha <= 0:  # pragma: no cover - covered by the strict bound above
        raise ValueError(f"alpha must be > 0 (ranges grow with distance), got {cfg.alpha!r}")
    _set(cfg, "area", check_area(cfg.area))
    starts = default_starts(cfg.num_robots) if cfg.robot_starts is None else cfg.robot_starts
    _set(cfg, "robot_starts", check_starts("robot_starts", starts, cfg.num_robots))
    if isinstance(cfg.source_position, str):
        if cfg.source_position != RANDOM:
            raise ValueError(f"source_position must be an (x, y) pair or 'random', got {cfg.source_position!r}")
    else:
        _set(cfg, "source_position", check_source("source_position", cfg.source_position, cfg.area))
    _number(cfg, "nlos_probability", low=0.0)
    if cfg.nlos_probability > 1.0:
        raise ValueError(f"nlos_probability must be in [0, 1], got {cfg.nlos_probability!r}")
    _number(cfg, "nlos_bias_max", low=0.0)
    if not isinstance(cfg.decentralised, (bool, np.bool_)):
        raise ValueError(f"decentralised must be True or False, got {cfg.decentralised!r}")
    _set(cfg, "decentralised", bool(cfg.decentralised))
    if cfg.communication_radius is not None:
        _number(cfg, "communication_radius", low=0.0, strict=True)
    _number(cfg, "message_dropout", low=0.0)
    if cfg.message_dropout >= 1.0:
        raise ValueError(f"message_dropout must be in [0, 1), got {cfg.message_dropout!r}")
    if not cfg.decentralised and (cfg.communication_radius is not None or cfg.message_dropout > 0):
        name = "communication_radius" if cfg.communication_radius is not None else "message_dropout"
        raise ValueError(f"{name} applies only with decentralised=True (the central filter hears every range)")
    if cfg.decentralised and cfg.belief != "rbpf":
        raise ValueError(f"decentralised needs belief='rbpf' (one RBPF per robot), got belief={cfg.belief!r}")
    if cfg.decentralised and cfg.sigma_c2 == 0 and (cfg.communication_radius is not None or cfg.message_dropout > 0):
        # a robot not heard is predicted with sigma_c widened by unheard_sigma / sigma_c: no spread at sigma_c = 0
        raise ValueError(
            "sigma_c2 must be > 0 with decentralised=True and a communication_radius or message_dropout "
            "(the robots a robot does not hear are predicted with a control error scaled from sigma_c)"
        )


def _validate_task(cfg: SLASSConfig) -> None:
    """The stop radius, d_min, the episode length, and the scenario's feasibility."""
    for name in ("d_min", "source_min_distance"):
        _number(cfg, name, low=0.0)
    if not isinstance(cfg.separation, str) or cfg.separation not in SEPARATIONS:
        raise ValueError(f"separation must be one of {SEPARATIONS}, got {cfg.separation!r}")
    if cfg.stop_radius is None:
        slack = slot_slack(cfg.separation)
        _set(cfg, "stop_radius", default_stop_radius(cfg.num_robots, cfg.d_min, cfg.step_length, slack))
    _number(cfg, "stop_radius", low=0.0)
    _count(cfg, "max_cycles")
    if not isinstance(cfg.agent_observation, str) or cfg.agent_observation not in AGENT_OBSERVATIONS:
        raise ValueError(f"agent_observation must be one of {AGENT_OBSERVATIONS}, got {cfg.agent_observation!r}")
    if not isinstance(cfg.stop_rule, str) or cfg.stop_rule not in STOP_RULES:
        raise ValueError(f"stop_rule must be one of {STOP_RULES}, got {cfg.stop_rule!r}")
    _number(cfg, "stop_confidence", low=0.0, strict=True)
    if cfg.stop_confidence >= 1.0:
        raise ValueError(f"stop_confidence must be in (0, 1), got {cfg.stop_confidence!r}")
    _number(cfg, "separation_risk", low=0.0, strict=True)
    if cfg.separation_risk >= 1.0:
        raise ValueError(f"separation_risk must be in (0, 1), got {cfg.separation_risk!r}")
    _number(cfg, "separation_margin", low=0.0)
    if cfg.random_source:
        check_random_source_feasible(cfg.area, cfg.starts_array, cfg.source_min_distance, cfg.stop_radius)
    else:
        check_starts_clear_of_source(cfg.starts_array, np.asarray(cfg.source_position), cfg.stop_radius)


def _validate_belief(cfg: SLASSConfig) -> None:
    """Particle counts (the paper's preset when None), the belief's name, jitter, resampling,
    the likelihood, the source recovery."""
    _count(cfg, "num_robot_particles", allow_none=True)
    _count(cfg, "num_source_particles", allow_none=True)
    m_r, m_s = default_particles(cfg.num_robots)
    if cfg.num_robot_particles is None:
        _set(cfg, "num_robot_particles", m_r)
    if cfg.num_source_particles is None:
        _set(cfg, "num_source_particles", m_s)
    if cfg.num_robot_particles * cfg.num_source_particles > MAX_PARTICLES:
        raise ValueError(
            f"num_robot_particles x num_source_particles must be at most {MAX_PARTICLES:g} "
            f"(memory), got {cfg.num_robot_particles} x {cfg.num_source_particles}"
        )
    if not isinstance(cfg.belief, str) or cfg.belief not in BELIEF_NAMES:
        raise ValueError(f"belief must be one of {sorted(BELIEF_NAMES)}, got {cfg.belief!r}")
    if not isinstance(cfg.two_stage_budget, str) or cfg.two_stage_budget not in TWO_STAGE_BUDGETS:
        raise ValueError(f"two_stage_budget must be one of {TWO_STAGE_BUDGETS}, got {cfg.two_stage_budget!r}")
    _number(cfg, "sigma_s2", low=0.0)
    _number(cfg, "resample_threshold", low=0.0)
    if cfg.resample_threshold > 1.0:
        raise ValueError(f"resample_threshold must be in [0, 1], got {cfg.resample_threshold!r}")
    if not isinstance(cfg.likelihood, str) or cfg.likelihood not in LIKELIHOODS:
        raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {cfg.likelihood!r}")
    _number(cfg, "robust_outlier_weight", low=0.0)
    if cfg.robust_outlier_weight >= 1.0:
        raise ValueError(f"robust_outlier_weight must be in [0, 1), got {cfg.robust_outlier_weight!r}")
    _number(cfg, "robust_outlier_range", low=0.0, strict=True)
    if not isinstance(cfg.source_recovery, (bool, np.bool_)):
        raise ValueError(f"source_recovery must be True or False, got {cfg.source_recovery!r}")
    _set(cfg, "source_recovery", bool(cfg.source_recovery))
    _number(cfg, "recovery_threshold", low=0.0, strict=True)
    _count(cfg, "recovery_patience")
    _number(cfg, "recovery_fraction", low=0.0, strict=True)
    if cfg.recovery_fraction > 1.0:
        raise ValueError(f"recovery_fraction must be in (0, 1], got {cfg.recovery_fraction!r}")


def _validate_rewards(cfg: SLASSConfig) -> None:
    """Reward weights: finite numbers."""
    for name in ("reward_progress", "reward_success", "reward_separation", "reward_time", "reward_estimate"):
        _number(cfg, name, high=1e12)
