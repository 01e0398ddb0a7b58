"""A belief class without a batched implementation, run for N envs by a loop (third-party beliefs)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..model.config import SLASSConfig
from .stopping import stop_probability


class LoopedBatch:
    """N single-env beliefs of ``cls`` behind the batched interface the task core uses.

    Any class registered with :func:`~slass_env.belief.register_belief` that has the
    constructor ``cls(config, rng, robot_starts=...)`` and the
    :class:`~slass_env.belief.Belief` interface runs in both environments this way; the
    paper's beliefs have compiled batched implementations instead (``batched_class``).
    """

    def __init__(self, cls: type, config: SLASSConfig, rngs: Sequence, *, robot_starts: ArrayLike | None = None):
        self.cls, self.config = cls, config
        self.num_envs = len(rngs)
        starts = config.starts_array if robot_starts is None else np.asarray(robot_starts, dtype=float)
        starts = np.broadcast_to(starts, (self.num_envs, config.num_robots, 2))
        self.beliefs = [cls(config, rng, robot_starts=s) for rng, s in zip(rngs, starts)]

    @property
    def healths(self) -> list:
        return [b.health for b in self.beliefs]

    def reinit(self, envs: Sequence[int], rngs: Sequence, robot_starts: Sequence[ArrayLike]) -> None:
        for j, n in enumerate(envs):
            self.beliefs[n] = self.cls(self.config, rngs[j], robot_starts=robot_starts[j])

    def _predict(self, controls: np.ndarray, envs: Sequence[int] | None = None) -> None:
        for n in range(self.num_envs) if envs is None else envs:
            self.beliefs[n].predict(controls[n])

    def _update(self, z_src: np.ndarray, z_rr: np.ndarray, envs: Sequence[int] | None = None) -> None:
        for j, n in enumerate(range(self.num_envs) if envs is None else envs):
            self.beliefs[n].update(z_src[j], z_rr[j])

    def robot_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        means, covs = zip(*(b.robot_estimate() for b in self.beliefs))
        return np.stack(means), np.stack(covs)

    def source_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        means, covs = zip(*(b.source_estimate() for b in self.beliefs))
        return np.stack(means), np.stack(covs)

    def stop_probabilities(self, radius: float | None = None) -> np.ndarray:
        """(N, K) each belief's ``stop_probability(radius)``; for a belief without one, the
        sum over its :meth:`source_hypotheses` (:func:`~slass_env.belief.stopping.stop_probability`)."""
        r = self.config.stop_radius if radius is None else radius
        rows = []
        for b in self.beliefs:
            if hasattr(b, "stop_probability"):
                rows.append(np.asarray(b.stop_probability(r), dtype=float))
            else:
                robots, robot_w, sources, source_w = (np.asarray(a)[None] for a in b.source_hypotheses())
                rows.append(stop_probability(robots, robot_w, sources, source_w, r)[0])
        return np.stack(rows)
