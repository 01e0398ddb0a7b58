"""The paper's information-theoretic controller (eq. 10-12, Algorithm 1, line 5)."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from slass_env.belief.rbpf import RBPF
from slass_env.belief.resampling import systematic_select
from slass_env.model.config import SLASSConfig
from slass_env.model.scenario import slot_slack

from ..approach import approach_directions, slots_needed
from ..base import Decision, Policy
from ..options import integer_option, real_option
from ..projection import feasible_directions
from .ascent import quasi_newton_ascent
from .decentralised import DecentralisedState, decide_decentralised
from .objective import MutualInformationObjective, check_mc_options


class MIGradientPolicy(Policy):
    """Projected gradient ascent of the predicted mutual information over the K controls.

    Objective (eq. 10-11): I(c) = sum_i w^(i) I(x0; z_{N+1,0} | robots = x^(i) + c), the
    belief read through ``belief.source_hypotheses()`` (for the RBPF every robot
    particle with its own source set; for the two-stage belief the robot estimate with
    its single source set), evaluated by one
    :class:`policies.mi.objective.MutualInformationObjective` per decision (its sample
    design is built once and shared by every evaluation of the decision).

    Variables: one heading per moving robot, c_k = step_length * u_k, ||u_k|| = 1
    (stopped robots keep c_k = 0).

    Algorithm, per decision:
        1. start from the previous decision's controls (warm start); on the first
           decision, and when the set of moving robots changed, from the headings toward
           the source estimate. With ``toward_start=True`` every decision starts from the
           better (in I) of the two (one more evaluation of eq. 10, by value: about a
           fifth of a decision; near the source it wins on some cycles, by ~1e-5 nats and
           a few degrees of heading);
        2. ``iterations`` (default 6) ascent steps: c <- P(c + eta g), g = dI/dc =
           sum_i dI/dx^(i) (the gradient with respect to the predicted robot positions);
           eta is set so that the largest per-robot change of c is ``step_angle``
           (default 0.5 rad at first, in chord length); P normalises each c_k to
           ``step_length`` and then projects onto the d_min constraint (eq. 12,
           :func:`policies.projection.feasible_directions`, on the estimated robot positions,
           with ``separation_margin`` (1 m) added between two moving robots so that the
           true robots also keep d_min despite localisation and control errors; a
           stopped robot only needs d_min, so it never locks the others out of the
           stop radius);
        3. a step that does not increase I is rejected and eta halved; the best feasible
           controls seen are returned;
        4. the ascent stops early once the first-order gain of the next projected step,
           ``g . (P(c + eta g) - c)``, is below ``tolerance`` (default 1e-4 nats, far
           below the Monte Carlo error of the objective, about 0.02 nats RMS): the
           previous decision's controls are usually already there, and a decision then
           costs two evaluations instead of eight. ``tolerance=0`` always runs the
           ``iterations`` steps.
    Only the kept start needs the gradient: the other is evaluated by value.
    A team larger than :func:`policies.approach.random_arrival_capacity` (K >= 5 with the
    paper's radius) would jam on the stop ring; its robots near the source take approach
    slots instead of the ascent's controls (:mod:`policies.approach`), projected the same
    way. Smaller teams, the paper's, are untouched.

    On a decentralised config (``SLASSConfig(decentralised=True)``) every robot decides
    for itself on its own belief, in a sequential greedy round
    (:mod:`policies.mi.decentralised`), with the same ascent and options.
    When the constraint cannot be met (robots already closer than d_min - 2 m), the
    projection takes the headings that maximise the smallest separation, and
    ``last_feasible`` is False for that cycle.

    Further keyword arguments (``**mc_options``) are the Monte Carlo options of the
    objective (:data:`policies.mi.objective.DEFAULT_MC_OPTIONS`); the range model
    of eq. (1) is the config's (:attr:`slass_env.SLASSConfig.range_model`).
    """

    name = "mi"
    requires_belief = "rbpf"

    def __init__(
        self,
        iterations: int = 6,
        step_angle: float = 0.5,
        separation_margin: float = 1.0,
        angle_tolerance: float = 0.01,
        toward_start: bool = False,
        **mc_options: Any,
    ) -> None:
        self.iterations = integer_option("iterations", iterations, 0)
        self.step_angle = real_option("step_angle", step_angle, 0.0, strict=True)
        self.separation_margin = real_option("separation_margin", separation_margin, 0.0)
        self.angle_tolerance = real_option("angle_tolerance", angle_tolerance, 0.0)
        if not isinstance(toward_start, (bool, np.bool_)):
            raise ValueError(f"toward_start must be a bool, got {toward_start!r}")
        self.toward_start = bool(toward_start)
        check_mc_options(mc_options)  # refused here, not at the first decision
        self.mc_options = mc_options
        self.last_feasible = True
        self.last_mi = float("nan")

    def reset(self, config: SLASSConfig, seed: int | None = None) -> None:
        super().reset(config, seed)
        self._range_model = config.range_model  # built once (a property that validates a new object)
        self._decentralised = DecentralisedState(config.num_robots)
        self._slots = slots_needed(config.num_robots, config.stop_radius, config.d_min, config.step_length)
        if config.separation == "chance":  # robots park only with room for their errors: the ring holds fewer
            room = config.d_min + slot_slack(config.separation)
            self._slots = config.num_robots >= 3 or slots_needed(
                config.num_robots, config.stop_radius, room, config.step_length
            )
        self._previous: np.ndarray | None = None
        # the ascent's estimate of -d2I/dtheta2, the next decision's warm start
        self._curvature: np.ndarray | None = None
        self._curvature_moving: np.ndarray | None = None

    def describe(self) -> dict:
        return {
            "name": self.name,
            "iterations": self.iterations,
            "step_angle": self.step_angle,
            "separation_margin": self.separation_margin,
            "angle_tolerance": self.angle_tolerance,
            "toward_start": self.toward_start,
            **self.mc_options,
        }

    def _hypotheses(self, belief):
        """The belief as eq. (10) reads it (:meth:`RBPF.source_hypotheses`), and whether its
        source weights are logs: an RBPF's log weights are passed as they are, so that only
        the rows the Monte Carlo selects are exponentiated."""
        if isinstance(belief, RBPF) and type(belief).source_hypotheses is RBPF.source_hypotheses:
            b = belief
            return b.robot_particles, b.robot_weights, b.source_particles, b.log_source_weights, True
        return (*belief.source_hypotheses(), False)

    def _act(self, decision: Decision) -> np.ndarray:
        cfg = decision.config
        if cfg.decentralised:
            return decide_decentralised(self, decision, self._decentralised, self._slots)
        step = cfg.step_length
        moving = ~decision.stopped
        if not moving.any():
            self.last_feasible = True
            return np.zeros((cfg.num_robots, 2))
        robots, _ = decision.robot_estimate
        source, source_cov = decision.source_estimate
        hyp_robots, hyp_w, src, src_w, log_w = self._hypotheses(decision.belief)
        # the filter's own belief: its values need no second scan (the filter reports its health)
        mi = MutualInformationObjective(
            hyp_w, src, src_w, range_model=self._range_model, check_values=False, log_source_weights=log_w,
            **self.mc_options,
        )  # fmt: skip

        def project(c):
            return feasible_directions(robots, c, moving, cfg.d_min, step, self.separation_margin, as_controls=True)

        def objective(c):
            value, g = mi.control_terms(hyp_robots, c)
            g = cast(np.ndarray, g)  # the gradient, asked for by default
            g[~moving] = 0.0
            return value, g

        same_movers = self._curvature_moving is not None and np.array_equal(self._curvature_moving, moving)
        if self._previous is not None and same_movers and not self.toward_start:
            # warm start: the previous decision's controls
            best_c, best_feasible = project(np.where(moving[:, None], self._previous, 0.0))
            best_val, best_g = objective(best_c)
        elif self._previous is None:
            best_c, best_feasible = project(source[None, :] - robots)
            best_val, best_g = objective(best_c)
        else:
            # the two starts; the one that is not kept needs no gradient
            best_c, best_feasible = project(source[None, :] - robots)
            prev_c, prev_feasible = project(np.where(moving[:, None], self._previous, 0.0))
            prev_val, prev_g = objective(prev_c)
            toward_val = mi.control_terms(hyp_robots, best_c, want_grad=False)[0]
            if prev_val > toward_val:
                best_c, best_feasible, best_val, best_g = prev_c, prev_feasible, prev_val, prev_g
            else:
                best_val, best_g = objective(best_c)
        warm = self._curvature if same_movers else None
        (best_c, best_val, best_feasible), self._curvature = quasi_newton_ascent(
            objective,
            project,
            (best_c, best_val, best_g, best_feasible),
            moving,
            step,
            iterations=self.iterations,
            trust=self.step_angle,
            angle_tolerance=self.angle_tolerance,
            curvature=warm,
        )
        self._curvature_moving = moving.copy()
        self._previous = best_c.copy()
        self.last_mi = float(best_val)
        if self._slots:
            slot_dirs, in_zone = approach_directions(
                robots, source, float(np.sqrt(np.trace(source_cov))), decision.stopped,
                cfg.stop_radius, cfg.d_min, step,
            )  # fmt: skip
            if in_zone.any():
                wanted = np.where(in_zone[:, None], slot_dirs * step, best_c)
                best_c, best_feasible = project(wanted)
        self.last_feasible = bool(best_feasible)
        return best_c / step


class TwoStagePolicy(MIGradientPolicy):
    """The two-stage benchmark (section IV): the same information objective and ascent,
    on the two-stage belief (:class:`slass_env.TwoStageFilter`), whose robot estimates are
    taken as the known robot positions.

    That belief has a single source set of M_r x M_s particles. The objective reads a
    subset of at most ``max_source_components`` (default 1000) of them, chosen by
    systematic selection on the weights with a fixed offset
    (:func:`slass_env.belief.resampling.systematic_select`, so the objective stays a
    smooth, deterministic function of the controls), each kept particle weighted by its
    number of picks. This keeps a decision's cost near the MI policy's on the RBPF.
    """

    name = "two-stage"
    requires_belief = "two_stage"

    def __init__(self, max_source_components: int = 1000, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if int(max_source_components) < 1:
            raise ValueError(f"max_source_components must be >= 1, got {max_source_components!r}")
        self.max_source_components = int(max_source_components)

    def describe(self) -> dict:
        return {**super().describe(), "max_source_components": self.max_source_components}

    def _hypotheses(self, belief):
        robots, robot_w, src, src_w = belief.source_hypotheses()
        n = self.max_source_components
        if src.shape[1] <= n:
            return robots, robot_w, src, src_w, False
        idx, counts = systematic_select(src_w[0] / src_w[0].sum(), n)
        return robots, robot_w, src[:, idx], (counts / n)[None, :], False
