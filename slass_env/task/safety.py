"""The separation chance constraint: a safety filter over any policy's controls.

Beyond the paper. Eq. (12) asks ||x_{N+1,k} - x_{N+1,l}|| >= d_min of the planned positions,
which the paper (and :mod:`policies.projection`) evaluates on the robots' *estimated*
positions. With ``SLASSConfig(separation="chance")`` the env asks it of the *true* positions,
with a probability the user chooses, for every pair (a moving robot and a stopped one too)::

    P(||x_k + u_k + n_k - x_l - u_l - n_l|| < d_min) <= delta        (delta = separation_risk)

taken from the robot belief itself: the joint robot particles x^(i) with weights w^(i)
(eq. 6-9) give it without a Gaussian assumption on the belief,

    risk_kl(u) = sum_i w^(i) Phi((d_min - ||x_k^(i) + u_k - x_l^(i) - u_l||) / s_kl),

where the motion noise n of eq. (3-4) (N(0, sigma_c^2 I) for each robot that moves) is
folded in along the line between the two robots: s_kl^2 = sigma_c^2 (m_k + m_l), m = 1 for
a robot with a nonzero control (the radial approximation of the noise's convolution, exact
to first order in s / d_min ~ 0.06). With sigma_c = 0 it is the weighted share of particles
closer than d_min, [d < d_min].

The filter (:class:`SafetyFilter`) keeps every robot's proposed control when every pair is
within the risk; otherwise it visits the moving robots in turn (a few Gauss-Seidel sweeps,
as the projection of eq. (12) does), and a robot one of whose pairs is over the risk takes,
given the others' current controls,
    1. the heading of the grid (:data:`NUM_HEADINGS`) closest in angle to its proposed one
       among those that keep each of its pairs within the risk, if one is within
       ``HOLD_ANGLE`` (90 degrees: it never moves against its policy's direction),
    2. otherwise a zero control (it holds: a robot that cannot park beside a stopped one
       waits outside rather than cutting in), if that keeps its pairs within the risk,
    3. otherwise the candidate (heading or hold) whose largest pair risk is smallest (ties:
       the largest smallest mean margin), moving the pair apart as fast as it can.
Stopped robots are fixed obstacles (their particles, their zero control). Eq. (12)'s
projection is the special case of a point-mass belief (one particle at the estimate),
sigma_c = 0 and no hold: risk <= delta is then d >= d_min on the estimates, and the
choice rule is :func:`policies.projection.project_controls`' (tested).

Decentralised (``SLASSConfig(decentralised=True)``, :meth:`SafetyFilter.filter_own`): robot
k filters its own control only, on its own filter's particles; it knows the control of a
robot it hears this cycle (the message), and a moving robot it does not hear may have moved
anywhere within ``step_length``: that pair's d_min grows by ``step_length`` (a lossy link
widens the constraint; robot k's own filter is wider there too, having predicted that robot
without its control).

Everything is numpy; the usual case (no pair at risk) costs one (M, K, K) evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

#: Candidate headings of a robot whose control is changed (every 2.5 degrees, as eq. (12)'s projection).
NUM_HEADINGS = 144

#: A heading further than this from the proposed one is not taken: the robot holds instead (rad).
HOLD_ANGLE = 0.5 * math.pi

#: Gauss-Seidel sweeps over the moving robots.
SWEEPS = 3

#: Headings evaluated at a time by :meth:`SafetyFilter._choose`, nearest the proposed one first.
CHUNK = 12


@dataclass(frozen=True)
class SafetyReport:
    """What the filter did on one cycle.

    adjusted: robots whose control it changed (a new heading, or a hold).
    held: robots it held in place (zero control, while their policy moved them).
    risk_proposed: the largest pair risk of the proposed controls (pairs of two stopped
        robots left out: no control changes them).
    risk: the largest pair risk of the returned controls (the same pairs).
    feasible: every pair's risk is at most delta after the filter.
    """

    adjusted: int = 0
    held: int = 0
    risk_proposed: float = 0.0
    risk: float = 0.0
    feasible: bool = True


def pair_risks(
    particles: np.ndarray, weights: np.ndarray, controls: np.ndarray, need: np.ndarray, sigma_c2: float
) -> np.ndarray:
    """(K, K) risk_kl of the module doc for ``particles (M, K, 2)``, normalised ``weights (M,)``,
    ``controls (K, 2)`` and the pairs' distances ``need (K, K)`` (m); the diagonal is 0."""
    planned = particles + controls[None]  # (M, K, 2)
    rel = planned[:, :, None, :] - planned[:, None, :, :]  # (M, K, K, 2)
    dist = np.hypot(rel[..., 0], rel[..., 1])
    moves = np.any(controls != 0.0, axis=1).astype(float)
    sd = np.sqrt(sigma_c2 * (moves[:, None] + moves[None, :]))
    risk = np.einsum("m,mkl->kl", weights, _closer(dist, need, sd))
    np.fill_diagonal(risk, 0.0)
    return risk


def _closer(dist: np.ndarray, need: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """P(distance < need) of each particle's planned distance ``dist``, with a radial noise of
    standard deviation ``sd`` (broadcast); the indicator where sd is 0."""
    need, sd = np.broadcast_arrays(need, sd)
    safe_sd = np.where(sd > 0, sd, 1.0)
    return np.where(sd > 0, ndtr((need - dist) / safe_sd), (dist < need).astype(float))


class SafetyFilter:
    """The chance-constrained safety filter of the module doc.

    d_min: the least true distance (m, eq. 12); step_length: ||c|| of a moving robot (m);
    delta: the largest tolerated probability that a pair ends closer than d_min;
    sigma_c2: the motion noise variance per axis (eq. 4; 0: none); margin: metres added to
    d_min in the risk (the belief margin, ``SLASSConfig.separation_margin``: the RBPF's robot
    cloud is narrower than its true error); allow_hold: a robot may be held (False, with
    sigma_c2 = 0, margin 0 and a point-mass belief: eq. (12)'s projection); exhaustive: the
    readable reference search (:meth:`_choose_reference`), the same choices.
    """

    def __init__(
        self,
        d_min: float,
        step_length: float,
        delta: float,
        sigma_c2: float = 0.0,
        margin: float = 0.0,
        *,
        allow_hold: bool = True,
        sweeps: int = SWEEPS,
        num_headings: int = NUM_HEADINGS,
        exhaustive: bool = False,
    ) -> None:
        for name, value, strict in (("d_min", d_min, False), ("step_length", step_length, True)):
            if not (isinstance(value, (int, float, np.number)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
            if strict and value == 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if not (isinstance(delta, (int, float, np.number)) and 0.0 <= delta < 1.0):
            raise ValueError(f"delta must be in [0, 1), got {delta!r}")
        if not (isinstance(sigma_c2, (int, float, np.number)) and math.isfinite(sigma_c2) and sigma_c2 >= 0):
            raise ValueError(f"sigma_c2 must be a finite number >= 0, got {sigma_c2!r}")
        self.d_min, self.step_length, self.delta = float(d_min), float(step_length), float(delta)
        self.sigma_c2 = float(sigma_c2)
        if not (isinstance(margin, (int, float, np.number)) and math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
        self.margin = float(margin)
        self.allow_hold = bool(allow_hold)
        self.sweeps = int(sweeps)
        self.exhaustive = bool(exhaustive)  # every candidate evaluated at once (the reference)
        angles = 2 * np.pi * np.arange(num_headings) / num_headings
        self._angles = angles
        self._ring = self.step_length * np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (H, 2)

    # ------------------------------------------------------------------ centralised
    def filter(
        self, particles: np.ndarray, weights: np.ndarray, controls: np.ndarray, stopped: np.ndarray
    ) -> tuple[np.ndarray, SafetyReport]:
        """Safe controls closest to ``controls (K, 2)`` given the joint robot belief
        ``particles (M, K, 2)``, ``weights (M,)`` (normalised) and ``stopped (K,)``."""
        k = controls.shape[0]
        views = np.broadcast_to(particles, (k, *particles.shape))
        w = np.broadcast_to(weights, (k, weights.shape[0]))
        heard = np.ones((k, k), dtype=bool)
        return self._run(views, w, controls, stopped, heard, np.full((k, k), self.d_min + self.margin))

    # ------------------------------------------------------------------ decentralised
    def filter_own(
        self,
        particles: np.ndarray,
        weights: np.ndarray,
        controls: np.ndarray,
        stopped: np.ndarray,
        heard: np.ndarray,
        known_stopped: np.ndarray,
    ) -> tuple[np.ndarray, SafetyReport]:
        """Each robot filters its own control on its own belief: robot k's particles
        ``particles[k] (M, K, 2)`` and ``weights[k] (M,)``, ``heard[k, l]`` (k hears l's
        message this cycle), ``known_stopped[k, l]`` (k knows l has stopped). A moving robot
        that k does not hear counts with a zero control and d_min + step_length."""
        k = controls.shape[0]
        unheard_mover = ~heard & ~known_stopped & ~np.eye(k, dtype=bool)
        d = self.d_min + self.margin
        need = np.where(unheard_mover, d + self.step_length, d)
        return self._run(particles, weights, controls, stopped, heard, need)

    # ------------------------------------------------------------------ the sweeps
    def _run(self, views, weights, controls, stopped, heard, need):
        k = controls.shape[0]
        stopped = np.asarray(stopped, dtype=bool)
        proposed = np.where(stopped[:, None], 0.0, np.asarray(controls, dtype=float))
        if k < 2:
            return proposed, SafetyReport()
        risk0 = self._risks(views, weights, proposed, heard, need, stopped)
        worst0 = float(risk0.max())
        if worst0 <= self.delta:
            return proposed, SafetyReport(0, 0, worst0, worst0, True)
        c = proposed.copy()
        desired = np.arctan2(proposed[:, 1], proposed[:, 0])
        movers = np.flatnonzero(~stopped)
        for _ in range(self.sweeps):
            for r in movers:
                c[r] = self._choose(views[r], weights[r], c, r, heard[r], need[r], proposed[r], desired[r])
            risk = self._risks(views, weights, c, heard, need, stopped)
            if risk.max() <= self.delta:
                break
        risk = self._risks(views, weights, c, heard, need, stopped)
        worst = float(risk.max())
        changed = np.any(c != proposed, axis=1)
        held = changed & ~np.any(c != 0.0, axis=1) & np.any(proposed != 0.0, axis=1)
        return c, SafetyReport(int(changed.sum()), int(held.sum()), worst0, worst, worst <= self.delta)

    def _risks(self, views, weights, c, heard, need, stopped):
        """(K, K): row k the risks of robot k's pairs on robot k's belief (its known controls);
        0 for a pair of stopped robots (nothing can change it: not the filter's to report)."""
        k = c.shape[0]
        if views.strides[0] == 0 and heard.all():  # one shared belief: one evaluation
            out = pair_risks(views[0], weights[0], c, need, self.sigma_c2)
        else:
            out = np.zeros((k, k))
            for r in range(k):
                known = np.where(heard[r][:, None], c, 0.0)
                known[r] = c[r]
                out[r] = pair_risks(views[r], weights[r], known, need, self.sigma_c2)[r]
        out[stopped[:, None] & stopped[None, :]] = 0.0
        return out

    def _setup(self, particles, c, r, heard_r, need_r):
        """Robot r's view of its pairs: the particles' offsets to the others' planned positions
        (M, K-1, 2), whether each other moves, and each pair's distance."""
        others = np.delete(np.arange(c.shape[0]), r)
        known = np.where(heard_r[others][:, None], c[others], 0.0)  # (K-1, 2)
        base = particles[:, r][:, None, :] - (particles[:, others] + known[None])  # (M, K-1, 2)
        return base, np.any(known != 0.0, axis=1).astype(float), need_r[others]

    def _candidate_risks(self, base, weights, other_moves, need, cand):
        """(risk (C, K-1), weighted mean distance (C, K-1)) of robot r's pairs for each of its
        candidate controls ``cand (C, 2)``."""
        rel = base[None] + cand[:, None, None, :]  # (C, M, K-1, 2)
        dist = np.hypot(rel[..., 0], rel[..., 1])
        moves = np.any(cand != 0.0, axis=1).astype(float)
        sd = np.sqrt(self.sigma_c2 * (moves[:, None] + other_moves[None, :]))[:, None, :]  # (C, 1, K-1)
        risk = np.einsum("m,hmo->ho", weights, _closer(dist, need[None, None, :], sd))
        return risk, np.einsum("m,hmo->ho", weights, dist)

    def _gaps(self, proposed_r, desired_r):
        """The grid's angular distances to the proposed heading (all 0 for a proposed hold)."""
        if np.any(proposed_r != 0.0):
            return np.abs(np.angle(np.exp(1j * (self._angles - desired_r))))
        return np.zeros(len(self._angles))  # a robot its policy holds: any safe heading, the first

    def _fallback(self, base, weights, other_moves, need):
        """Rule 3: the grid's heading (or the hold) with the smallest largest risk, then the largest margin."""
        cand = np.vstack([self._ring, np.zeros((1, 2))]) if self.allow_hold else self._ring
        risk, mean_dist = self._candidate_risks(base, weights, other_moves, need, cand)
        worst = risk.max(axis=1)
        margin = (mean_dist - need[None, :]).min(axis=1)
        best = min(range(len(cand)), key=lambda h: (worst[h], -margin[h]))
        return cand[best]

    def _choose(self, particles, weights, c, r, heard_r, need_r, proposed_r, desired_r):
        """Robot r's control given the others' current ``c`` (rule 1-3 of the module doc).

        The grid is evaluated in chunks of :data:`CHUNK` headings, nearest the proposed one
        first (ties: the lower index), and the search stops at the first chunk with a safe
        heading: the choice of :meth:`_choose_reference`, which evaluates every candidate
        (compared in the tests), at a fraction of its cost when a small turn suffices.
        """
        if self.exhaustive:
            return self._choose_reference(particles, weights, c, r, heard_r, need_r, proposed_r, desired_r)
        base, other_moves, need = self._setup(particles, c, r, heard_r, need_r)
        risk, _ = self._candidate_risks(base, weights, other_moves, need, c[r][None])
        if np.all(risk <= self.delta):
            return c[r]
        gap = self._gaps(proposed_r, desired_r)
        order = np.lexsort((np.arange(len(gap)), gap))
        if self.allow_hold:
            order = order[gap[order] <= HOLD_ANGLE + 1e-12]
        for lo in range(0, len(order), CHUNK):
            idx = order[lo : lo + CHUNK]
            risk, _ = self._candidate_risks(base, weights, other_moves, need, self._ring[idx])
            ok = np.all(risk <= self.delta, axis=1)
            if ok.any():
                return self._ring[idx[int(np.argmax(ok))]]
        if self.allow_hold:
            risk, _ = self._candidate_risks(base, weights, other_moves, need, np.zeros((1, 2)))
            if np.all(risk <= self.delta):
                return np.zeros(2)
        return self._fallback(base, weights, other_moves, need)

    def _choose_reference(self, particles, weights, c, r, heard_r, need_r, proposed_r, desired_r):
        """:meth:`_choose` evaluating every candidate at once (the readable reference)."""
        base, other_moves, need = self._setup(particles, c, r, heard_r, need_r)
        cand = np.vstack([c[r][None], self._ring, np.zeros((1, 2))])  # current, the grid, hold
        risk, _ = self._candidate_risks(base, weights, other_moves, need, cand)
        ok = np.all(risk <= self.delta, axis=1)
        if ok[0]:
            return c[r]
        gap = self._gaps(proposed_r, desired_r)
        ring_ok = ok[1:-1]
        usable = ring_ok & (gap <= HOLD_ANGLE + 1e-12) if self.allow_hold else ring_ok
        if usable.any():
            return self._ring[int(np.argmin(np.where(usable, gap, np.inf)))]
        if self.allow_hold and ok[-1]:
            return np.zeros(2)
        return self._fallback(base, weights, other_moves, need)
