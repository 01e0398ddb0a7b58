"""The ground truth: true robot and source positions, the stop rule, the measurements."""

from __future__ import annotations

import numpy as np

from .config import SLASSConfig
from .geometry import distances, pair_indices
from .motion import motion_step, unit_controls
from .range_model import measure
from .scenario import Scenario


class World:
    """The simulated world of section II: K robots and a stationary source.

    Two generators drive it, so that a seeded trial sees the same noise whatever the
    policy does (common random numbers): ``measurement_rng`` draws the range noise
    (eq. 1, K + K(K-1)/2 standard normals a cycle, source ranges first), ``motion_rng``
    the control errors (eq. 3, 2K standard normals a cycle).

    ``scenario`` gives the starts and the source; ``None`` takes the config's fixed ones.

    Stop rule (section IV): a robot within ``stop_radius`` of the source stops for good:
    its control is set to zero and it no longer moves, but it keeps measuring.
    """

    def __init__(
        self,
        config: SLASSConfig,
        measurement_rng: np.random.Generator,
        motion_rng: np.random.Generator,
        scenario: Scenario | None = None,
    ) -> None:
        self.config = config
        self.range_model = config.range_model
        self.measurement_rng = measurement_rng
        self.motion_rng = motion_rng
        if scenario is None:
            scenario = Scenario(config.starts_array, config.source_array)
        self.scenario = scenario
        self.robot_positions = np.array(scenario.robot_starts, dtype=float)
        self.source_position = np.array(scenario.source_position, dtype=float)
        self.stopped = self.distances_to_source() <= config.stop_radius
        self.cycle = 0
        self._pairs = pair_indices(config.num_robots)

    def controls_from_directions(self, directions: np.ndarray) -> np.ndarray:
        """Unit-norm controls (times ``step_length``) along ``directions (K, 2)``; zero for stopped robots."""
        c = unit_controls(directions, self.config.step_length)
        c[self.stopped] = 0.0
        return c

    def move(self, controls: np.ndarray) -> None:
        """Apply ``controls (K, 2)`` with control error (eq. 3), then the stop rule."""
        cfg = self.config
        controls = np.where(self.stopped[:, None], 0.0, controls)
        self.robot_positions = motion_step(self.robot_positions, controls, cfg.sigma_c2, self.motion_rng)
        self.stopped = self.stopped | (self.distances_to_source() <= cfg.stop_radius)
        self.cycle += 1

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """The K source ranges and K(K-1)/2 robot ranges of this cycle (eq. 1-2)."""
        return measure(self.robot_positions, self.source_position, self.range_model, self.measurement_rng)

    # ------------------------------------------------------------ ground-truth metrics
    def distances_to_source(self) -> np.ndarray:
        return distances(self.robot_positions, self.source_position[None, :])

    def pair_distances(self) -> np.ndarray:
        k1, k2 = self._pairs
        return distances(self.robot_positions[k1], self.robot_positions[k2])

    def pair_close(self) -> np.ndarray:
        """(P,) bool: pairs closer than d_min now."""
        return self.pair_distances() < self.config.d_min

    def close_pairs_per_robot(self) -> np.ndarray:
        """(K,) the number of pairs closer than d_min each robot is part of."""
        out = np.zeros(self.config.num_robots)
        close = self.pair_close()
        np.add.at(out, self._pairs[0], close)
        np.add.at(out, self._pairs[1], close)
        return out

    def min_separation(self) -> float:
        """Smallest distance between two robots (inf for a single robot)."""
        d = self.pair_distances()
        return float(d.min()) if d.size else float("inf")

    def separation_violations(self) -> int:
        """Number of robot pairs closer than d_min now."""
        return int(np.sum(self.pair_close()))

    @property
    def success(self) -> bool:
        """Every robot has stopped within the stop radius."""
        return bool(self.stopped.all())
