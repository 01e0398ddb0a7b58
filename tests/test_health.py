"""FilterHealth records: standalone, as views of a batched belief's HealthTable rows."""

from __future__ import annotations

import pickle

import numpy as np

from slass_env import SLASSConfig
from slass_env.belief import BatchedRBPF
from slass_env.belief.health import FilterHealth


def test_a_standalone_record_holds_its_numbers():
    h = FilterHealth(gated_ranges=2, last_gated=["source[0]"])
    h.weight_resets += 1
    h.record_gated("robot", np.array([True, False]))
    assert h.as_dict() == {
        "gated_ranges": 3,
        "weight_resets": 1,
        "robot_resamples": 0,
        "source_resamples": 0,
        "last_gated": ["source[0]", "robot[1]"],
        "recoveries": 0,
        "recovery_streak": 0,
    }
    assert h == pickle.loads(pickle.dumps(h)) and h != FilterHealth()
    assert "gated_ranges=3" in repr(h)


def test_batch_records_are_rows_of_the_table_and_keep_their_episode():
    cfg = SLASSConfig.paper(2, num_robot_particles=6, num_source_particles=5)
    b = BatchedRBPF(cfg, [np.random.default_rng(s) for s in range(3)])
    b.update(np.full((3, 2), 80.0), np.full((3, 1), 5.0))
    old = b.healths[1]
    assert old.robot_resamples == 1 and b.health_table.counts[1, 2] == 1
    b.update(np.full((2, 2), 80.0), np.full((2, 1), 5.0), envs=[0, 1])  # a partial update writes back
    assert [h.robot_resamples for h in b.healths] == [2, 2, 1]
    b.reinit([1], [np.random.default_rng(9)], [cfg.starts_array])
    assert old.robot_resamples == 2 and b.healths[1].robot_resamples == 0  # the old record keeps its numbers
    twin = pickle.loads(pickle.dumps(b))
    assert [h.as_dict() for h in twin.healths] == [h.as_dict() for h in b.healths]
