"""Finite values that would overflow downstream, and non-numeric kinds, are refused up front
with a ValueError naming the field; an ended episode cannot be stepped on."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import SMALL

from slass_env import RBPF, SLASSConfig, TwoStageFilter
from slass_env.envs.gym_env import SLASSEnv


@pytest.mark.parametrize(
    "field, value",
    [
        ("robot_starts", ((1e200, 0.0), (5.0, 0.0))),
        ("step_length", 1e200),
        ("area", (-1e308, -1e308, 1e308, 1e308)),
        ("source_position", (1e200, 1e200)),
        ("d_min", 1e200),
        ("stop_radius", 1e300),
        ("sigma_c2", 1e300),
    ],
)
def test_config_refuses_finite_values_that_overflow(field, value):
    with pytest.raises(ValueError, match=field):
        SLASSConfig(num_robots=2, **{field: value})


def _kinds():
    return {
        "timedelta64": np.array([1, 2, 3, 4], dtype="timedelta64[s]"),
        "datetime64": np.array(["2026-01-01"] * 4, dtype="datetime64[D]"),
        "complex": np.array([1 + 1j, 0, 0, 1]),
        "object": np.array([1.0, 0.0, 0.0, 1.0], dtype=object),
        "bool": np.array([True, False, False, True]),
        "str": np.array(["1", "0", "0", "1"]),
    }


@pytest.mark.parametrize("kind", list(_kinds()))
def test_env_refuses_non_numeric_action_kinds_and_changes_nothing(kind):
    env = SLASSEnv(num_robots=2, **SMALL)
    env.reset(seed=0)
    before = env.true_robot_positions.copy()
    with pytest.raises(ValueError, match="action"):
        env.step(_kinds()[kind])
    assert np.array_equal(before, env.true_robot_positions) and env.core.world.cycle == 0


@pytest.mark.parametrize("cls", [RBPF, TwoStageFilter])
def test_filters_refuse_controls_that_would_overflow(cls):
    f = cls(SLASSConfig(num_robots=2, **SMALL), rng=0)
    rp = np.array(f.robot_particles)
    with pytest.raises(ValueError, match="controls"):
        f.predict(np.array([[1e200, 0.0], [0.0, 0.0]]))
    assert np.array_equal(rp, f.robot_particles)
    with pytest.raises(ValueError, match="controls"):
        f.predict(np.array([[1, 0], [0, 1]], dtype="timedelta64[s]"))


def test_stepping_after_termination_raises_instead_of_paying_the_bonus_again():
    env = SLASSEnv(num_robots=1, robot_starts=((94.5, 100.0),), **SMALL)
    env.reset(seed=0)
    _, reward, term, _, info = env.step(np.array([1.0, 0.0], np.float32))
    assert term and info["is_success"] and reward > 9.0
    with pytest.raises(RuntimeError, match="over"):
        env.step(np.array([1.0, 0.0], np.float32))
    env.reset(seed=1)  # and reset makes it usable again
    env.step(np.array([1.0, 0.0], np.float32))
