"""Observation vectors built from the belief (never the ground truth), normalised and bounded.

Lengths are normalised by ``L``, half the larger side of the explored area (75 m in the
paper), positions are taken relative to the area's centre, and measured ranges by the
area's diagonal ``D`` (212 m). Every entry is clipped into its block's bounds, so the
bounds hold even when a robot wanders far outside the area. The builders work on N envs
at once (leading env axis); one env is the case N = 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..model.config import SLASSConfig
from ..model.geometry import pair_indices

if TYPE_CHECKING:
    from ..belief.base import Belief


@dataclass(frozen=True)
class Block:
    name: str
    size: int
    low: float
    high: float
    doc: str


def _blocks_global(k: int, p: int) -> list[Block]:
    return [
        Block("robot_estimates", 2 * k, -2.0, 2.0, "estimated (x, y) of each robot, (x - centre) / L"),
        Block("robot_std", 2 * k, 0.0, 1.0, "std of each robot estimate along x and y, / L"),
        Block("source_relative", 2 * k, -3.0, 3.0, "source estimate minus each robot's estimate, / L"),
        Block("source_cov", 3, -1.0, 1.0, "source estimate (std_x / L, std_y / L, correlation)"),
        Block("source_ranges", k, -1.0, 2.0, "latest measured source -> robot ranges, / D"),
        Block("robot_ranges", p, -1.0, 2.0, "latest measured robot pair ranges (0,1), (0,2), ..., / D"),
        Block("stopped", k, 0.0, 1.0, "1 if the robot has stopped (by the stop rule)"),
        Block("time_left", 1, 0.0, 1.0, "remaining cycles / max_cycles"),
    ]


def _blocks_agent(k: int) -> list[Block]:
    o = k - 1
    return [
        Block("own_estimate", 2, -2.0, 2.0, "own estimated (x, y), (x - centre) / L"),
        Block("own_std", 2, 0.0, 1.0, "std of the own estimate along x and y, / L"),
        Block("source_relative", 2, -3.0, 3.0, "source estimate minus own estimate, / L"),
        Block("source_cov", 3, -1.0, 1.0, "source estimate (std_x / L, std_y / L, correlation)"),
        Block("source_range", 1, -1.0, 2.0, "latest measured source range to this robot, / D"),
        Block("robot_ranges", o, -1.0, 2.0, "latest measured ranges to the other robots (in index order), / D"),
        Block("others_relative", 2 * o, -3.0, 3.0, "other robots' estimates minus own estimate, / L"),
        Block("stopped", k, 0.0, 1.0, "stopped flags: own first, then the others in index order"),
        Block("time_left", 1, 0.0, 1.0, "remaining cycles / max_cycles"),
    ]


#: Others a robot sees in the ``"neighbours"`` layout (teams of up to 5 are seen whole).
MAX_NEIGHBOURS = 4


def _blocks_neighbours(m: int = MAX_NEIGHBOURS) -> list[Block]:
    return [
        Block("own_estimate", 2, -2.0, 2.0, "own estimated (x, y), (x - centre) / L"),
        Block("own_std", 2, 0.0, 1.0, "std of the own estimate along x and y, / L"),
        Block("source_relative", 2, -3.0, 3.0, "source estimate minus own estimate, / L"),
        Block("source_cov", 3, -1.0, 1.0, "source estimate (std_x / L, std_y / L, correlation)"),
        Block("source_range", 1, -1.0, 2.0, "latest measured source range to this robot, / D"),
        Block("own_stopped", 1, 0.0, 1.0, "1 if this robot has stopped"),
        Block("time_left", 1, 0.0, 1.0, "remaining cycles / max_cycles"),
        Block("neighbours_relative", 2 * m, -3.0, 3.0, "nearest others' estimates minus own, nearest first, / L"),
        Block("neighbours_range", m, -1.0, 2.0, "latest measured range to each of them, / D"),
        Block("neighbours_stopped", m, 0.0, 1.0, "1 if that neighbour has stopped"),
        Block("neighbours_present", m, 0.0, 1.0, "1 for a neighbour, 0 for padding (fewer than 4 others)"),
    ]


class ObservationBuilder:
    """Builds the centralised (Gymnasium) and per-robot (PettingZoo) observations."""

    def __init__(self, config: SLASSConfig):
        self.config = config
        k = config.num_robots
        self.k1, self.k2 = pair_indices(k)
        x0, y0, x1, y1 = config.area
        self.centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        self.scale = max(x1 - x0, y1 - y0) / 2
        self.diag = config.area_diagonal
        self.global_blocks = _blocks_global(k, len(self.k1))
        self.neighbours = config.agent_observation == "neighbours"
        self.agent_blocks = _blocks_neighbours() if self.neighbours else _blocks_agent(k)
        self.global_bounds = self.bounds(self.global_blocks)
        self.agent_bounds = self.bounds(self.agent_blocks)

    @staticmethod
    def bounds(blocks: list[Block]) -> tuple[np.ndarray, np.ndarray]:
        low = np.concatenate([np.full(b.size, b.low, dtype=np.float32) for b in blocks])
        high = np.concatenate([np.full(b.size, b.high, dtype=np.float32) for b in blocks])
        return low, high

    @staticmethod
    def table(blocks: list[Block]) -> str:
        """A markdown table of the blocks (index range, name, bounds, meaning)."""
        rows, i = ["| index | name | bounds | meaning |", "|---|---|---|---|"], 0
        for b in blocks:
            rows.append(f"| {i}..{i + b.size - 1} | {b.name} | [{b.low:g}, {b.high:g}] | {b.doc} |")
            i += b.size
        return "\n".join(rows)

    def _summary(self, estimates, source_ranges, robot_ranges, stopped, cycle):
        """Belief statistics common to both layouts, normalised, for N envs.

        ``estimates = (robot means (N, K, 2), robot covs (N, K, 2, 2), source means (N, 2),
        source covs (N, 2, 2))``; ranges ``(N, K)``, ``(N, P)``; ``stopped (N, K)``; ``cycle (N,)``.
        """
        cfg = self.config
        r_mean, r_cov, s_mean, s_cov = estimates
        robots = (r_mean - self.centre) / self.scale
        robot_std = np.sqrt(np.maximum(np.diagonal(r_cov, axis1=-2, axis2=-1), 0.0)) / self.scale
        source_rel = (s_mean[:, None, :] - r_mean) / self.scale
        sd = np.sqrt(np.maximum(np.diagonal(s_cov, axis1=-2, axis2=-1), 0.0))
        sx, sy = sd[:, 0], sd[:, 1]
        both = (sx > 0) & (sy > 0)
        rho = np.divide(s_cov[:, 0, 1], sx * sy, out=np.zeros_like(sx), where=both)
        source_cov = np.stack([sx / self.scale, sy / self.scale, rho], axis=-1)
        time_left = (np.maximum(cfg.max_cycles - np.asarray(cycle), 0) / cfg.max_cycles)[:, None]
        return dict(
            robots=robots,
            robot_std=robot_std,
            source_rel=source_rel,
            source_cov=source_cov,
            src=np.asarray(source_ranges) / self.diag,
            rr=np.asarray(robot_ranges) / self.diag,
            stopped=np.asarray(stopped, dtype=float),
            time_left=time_left,
        )

    def centralised_batch(
        self,
        estimates: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        source_ranges: ArrayLike,
        robot_ranges: ArrayLike,
        stopped: ArrayLike,
        cycle: ArrayLike,
    ) -> np.ndarray:
        """(N, D) centralised observations of N envs (arguments as :meth:`_summary`)."""
        s = self._summary(estimates, source_ranges, robot_ranges, stopped, cycle)
        n = s["robots"].shape[0]
        parts = [
            s["robots"].reshape(n, -1),
            s["robot_std"].reshape(n, -1),
            s["source_rel"].reshape(n, -1),
            s["source_cov"],
            s["src"],
            s["rr"],
            s["stopped"],
            s["time_left"],
        ]
        return self._finish(parts, self.global_bounds)

    def per_agent_batch(
        self,
        estimates: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        source_ranges: ArrayLike,
        robot_ranges: ArrayLike,
        stopped: ArrayLike,
        cycle: ArrayLike,
    ) -> np.ndarray:
        """(N, K, D_agent) per-robot observations of N envs (arguments as :meth:`_summary`)."""
        s = self._summary(estimates, source_ranges, robot_ranges, stopped, cycle)
        n, k = s["robots"].shape[:2]
        # pair range matrix for "ranges to the other robots"
        rr = np.zeros((n, k, k))
        rr[:, self.k1, self.k2] = s["rr"]
        rr[:, self.k2, self.k1] = s["rr"]
        if self.neighbours:
            return self._neighbours(s, rr)
        out = []
        for i in range(k):
            others = [j for j in range(k) if j != i]
            parts = [
                s["robots"][:, i],
                s["robot_std"][:, i],
                s["source_rel"][:, i],
                s["source_cov"],
                s["src"][:, i : i + 1],
                rr[:, i, others],
                (s["robots"][:, others] - s["robots"][:, i : i + 1]).reshape(n, -1),
                s["stopped"][:, [i] + others],
                s["time_left"],
            ]
            out.append(self._finish(parts, self.agent_bounds))
        return np.stack(out, axis=1)

    def _neighbours(self, s: dict, rr: np.ndarray) -> np.ndarray:
        """The ``"neighbours"`` layout: each robot sees the nearest ``MAX_NEIGHBOURS``
        others by estimated distance (ties: lower index first), nearest first, padded with
        zeros (``present = 0``): invariant to the others' order and of one size for every K."""
        n, k = s["robots"].shape[:2]
        m, used = MAX_NEIGHBOURS, min(MAX_NEIGHBOURS, k - 1)
        rel = s["robots"][:, None, :, :] - s["robots"][:, :, None, :]  # (N, K, K, 2): j relative to i
        dist = np.hypot(rel[..., 0], rel[..., 1])
        dist[:, np.arange(k), np.arange(k)] = np.inf  # never oneself
        order = np.argsort(dist, axis=-1, kind="stable")[:, :, :used]  # (N, K, used)
        pad = lambda a: np.concatenate([a, np.zeros((*a.shape[:2], m - used, *a.shape[3:]))], axis=2)  # noqa: E731
        near_rel = pad(np.take_along_axis(rel, order[..., None], axis=2))
        near_rr = pad(np.take_along_axis(rr, order, axis=2))
        stopped = np.broadcast_to(s["stopped"][:, None, :], (n, k, k))
        near_stopped = pad(np.take_along_axis(stopped, order, axis=2))
        present = pad(np.ones((n, k, used)))
        parts = [
            s["robots"],
            s["robot_std"],
            s["source_rel"],
            np.broadcast_to(s["source_cov"][:, None, :], (n, k, 3)),
            s["src"][:, :, None],
            s["stopped"][:, :, None],
            np.broadcast_to(s["time_left"][:, None, :], (n, k, 1)),
            near_rel.reshape(n, k, 2 * m),
            near_rr,
            near_stopped,
            present,
        ]
        return self._finish(parts, self.agent_bounds)

    def centralised(
        self, belief: Belief, source_ranges: ArrayLike, robot_ranges: ArrayLike, stopped: ArrayLike, cycle: int
    ) -> np.ndarray:
        """The centralised observation of one env from its ``belief`` (a :class:`Belief`)."""
        return self.centralised_batch(*_one(belief, source_ranges, robot_ranges, stopped, cycle))[0]

    def per_agent(
        self, belief: Belief, source_ranges: ArrayLike, robot_ranges: ArrayLike, stopped: ArrayLike, cycle: int
    ) -> list[np.ndarray]:
        """The K per-robot observations of one env from its ``belief``."""
        return list(self.per_agent_batch(*_one(belief, source_ranges, robot_ranges, stopped, cycle))[0])

    def _finish(self, parts, bounds) -> np.ndarray:
        v = np.concatenate([np.asarray(p, dtype=float) for p in parts], axis=-1)
        low, high = bounds
        v = np.nan_to_num(v, nan=0.0, posinf=1e6, neginf=-1e6)
        return np.clip(v.astype(np.float32), low, high)


def _one(belief, source_ranges, robot_ranges, stopped, cycle) -> tuple:
    """One env's belief estimates and readings with a leading env axis of one."""
    r_mean, r_cov = belief.robot_estimate()
    s_mean, s_cov = belief.source_estimate()
    estimates = (r_mean[None], r_cov[None], s_mean[None], s_cov[None])
    rows = (np.asarray(a, dtype=float)[None] for a in (source_ranges, robot_ranges, stopped))
    return (estimates, *rows, np.array([cycle]))
