"""The decentralised MI controller: every robot maximises eq. (10) over its own control.

Beyond the paper (its stated future work). On a ``SLASSConfig(decentralised=True)``
:class:`policies.mi.MIGradientPolicy` runs this instead of the joint ascent. Robot k reads
only its own belief (:meth:`slass_env.belief.decentralised.DecentralisedBelief.robot_belief`)
and what it heard.

**Coordination: sequential greedy, one message round.** Robots decide in index order.
Robot k fixes the others' controls: for a robot j < k that it heard this cycle, the control
j has just decided and broadcast (a decision message, :data:`~slass_env.belief.decentralised.DECISION_BYTES`);
for any other robot, the last control k heard from it (zero if k knows it stopped).
It then runs the same quasi-Newton ascent of the predicted MI (eq. 10-11) as the central
controller (:func:`policies.mi.ascent.quasi_newton_ascent`) over its own heading alone, on
its own belief, and projects onto eq. (12) against the others' planned positions as it
estimates them (d_min + ``separation_margin`` from a robot it believes moving, d_min from
a stopped one). With approach slots (:mod:`policies.approach`, large teams) it takes its
slot from its own estimates. One decision message per robot per cycle: K messages.
The decision message round uses the cycle's links (the same radius and losses).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..approach import approach_directions
from ..projection import project_one
from .ascent import quasi_newton_ascent
from .objective import MutualInformationObjective


class DecentralisedState:
    """Each robot's memory between decisions: its previous control and ascent curvature."""

    def __init__(self, num_robots: int):
        self.previous: list[np.ndarray | None] = [None] * num_robots
        self.curvature: list[np.ndarray | None] = [None] * num_robots


def decide_decentralised(policy: Any, decision: Any, state: DecentralisedState, slots: bool) -> np.ndarray:
    """The K robots' directions (K, 2), each decided by its robot (see the module doc).

    ``policy`` is the :class:`policies.mi.MIGradientPolicy` (its ascent and MC options);
    ``decision.belief`` a :class:`~slass_env.belief.decentralised.DecentralisedBelief`.
    """
    cfg = decision.config
    k_n, step = cfg.num_robots, cfg.step_length
    stopped = np.asarray(decision.stopped, dtype=bool)
    team = decision.belief
    heard, known_c, known_stop = team.heard, team.known_controls, team.known_stopped
    decided = np.zeros((k_n, 2))
    feasible_all = True
    for k in range(k_n):
        if stopped[k]:
            continue
        belief = team.robot_belief(k)
        # the others' controls as robot k knows them
        others = np.where(known_stop[k][:, None], 0.0, known_c[k])
        earlier = (np.arange(k_n) < k) & heard[k]
        others = np.where(earlier[:, None], decided, others)
        others[k] = 0.0
        believed_moving = np.any(others != 0.0, axis=1)
        believed_moving[k] = True
        need = np.where(believed_moving, cfg.d_min + policy.separation_margin, cfg.d_min)
        robots, _ = belief.robot_estimate()
        source, source_cov = belief.source_estimate()
        moving = np.zeros(k_n, dtype=bool)
        moving[k] = True
        hyp_robots, hyp_w, src, src_w, log_w = policy._hypotheses(belief)
        mi = MutualInformationObjective(
            hyp_w, src, src_w, range_model=policy._range_model, check_values=False, log_source_weights=log_w,
            **policy.mc_options,
        )  # fmt: skip

        def project(c, k=k, others=others, robots=robots, need=need):
            want = others.copy()
            want[k] = c[k]
            return project_one(robots, want, k, need, step)

        def objective(c, k=k, hyp_robots=hyp_robots, mi=mi):
            value, g = mi.control_terms(hyp_robots, c)
            g[np.arange(k_n) != k] = 0.0
            return value, g

        previous = state.previous[k]
        start = np.zeros((k_n, 2))
        start[k] = previous if previous is not None else source - robots[k]
        c0, f0 = project(start)
        v0, g0 = objective(c0)
        (best_c, _, feasible), state.curvature[k] = quasi_newton_ascent(
            objective, project, (c0, v0, g0, f0), moving, step,
            iterations=policy.iterations, trust=policy.step_angle, angle_tolerance=policy.angle_tolerance,
            curvature=state.curvature[k],
        )  # fmt: skip
        if slots:
            own_stopped = known_stop[k].copy()
            own_stopped[k] = False
            dirs, zone = approach_directions(
                robots, source, float(np.sqrt(np.trace(source_cov))), own_stopped, cfg.stop_radius, cfg.d_min, step
            )
            if zone[k]:
                wanted = best_c.copy()
                wanted[k] = dirs[k] * step
                best_c, feasible = project(wanted)
        decided[k] = best_c[k]
        state.previous[k] = best_c[k].copy()
        feasible_all &= bool(feasible)
    policy.last_feasible = feasible_all
    return decided / step
