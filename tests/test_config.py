"""SLASSConfig: the paper's defaults and presets, and validation that names the field."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re

import numpy as np
import pytest

from slass_env import SLASSConfig
from slass_env.model.config import PAPER_PARTICLES, default_particles
from slass_env.model.scenario import PAPER_STARTS, default_starts


# ---------------------------------------------------------------- defaults and presets
def test_defaults_are_the_papers():
    c = SLASSConfig()
    assert c.num_robots == 2
    assert c.robot_starts == ((0.0, 0.0), (5.0, 0.0))
    assert c.source_position == (100.0, 100.0)
    assert c.area == (0.0, 0.0, 150.0, 150.0)
    assert (c.alpha0, c.alpha, c.sigma_z2) == (0.0, 1.0, 0.1)
    assert c.sigma_c2 == 0.025 and 2 * c.sigma_c2 == pytest.approx(0.05)  # E||n||^2 = 0.05
    assert c.sigma_s2 == 0.1
    assert c.step_length == 1.0
    assert c.stop_radius == 5.0
    assert c.d_min == 4.0
    assert c.max_cycles == 500
    assert (c.num_robot_particles, c.num_source_particles) == (100, 100)
    assert c.belief == "rbpf"
    assert c.resample_threshold == 1.0  # resample both levels every cycle, as the paper
    assert c.range_variance_floor > 0


@pytest.mark.parametrize("k, particles", [(1, (30, 30)), (2, (100, 100)), (3, (300, 300))])
def test_paper_presets(k, particles):
    c = SLASSConfig.paper(k)
    assert c.num_robots == k
    assert (c.num_robot_particles, c.num_source_particles) == particles
    assert c.robot_starts == PAPER_STARTS[:k]
    # the plain constructor follows the same preset
    d = SLASSConfig(num_robots=k)
    assert (d.num_robot_particles, d.num_source_particles) == particles
    assert PAPER_PARTICLES[k] == particles == default_particles(k)


def test_paper_preset_overrides_and_rejects():
    c = SLASSConfig.paper(2, num_robot_particles=50, sigma_z2=0.2)
    assert (c.num_robot_particles, c.num_source_particles, c.sigma_z2) == (50, 100, 0.2)
    with pytest.raises(ValueError, match="num_robots"):
        SLASSConfig.paper(4)
    with pytest.raises(ValueError, match="bogus"):
        SLASSConfig.paper(2, bogus=1)


def test_starts_k3():
    assert SLASSConfig(num_robots=3).robot_starts == ((0.0, 0.0), (5.0, 0.0), (0.0, 5.0))


@pytest.mark.parametrize("k", [4, 5, 7, 10, 16, 30])
def test_default_starts_beyond_three_distinct_and_apart(k):
    c = SLASSConfig(num_robots=k)
    starts = np.array(c.robot_starts)
    assert starts.shape == (k, 2)
    assert tuple(map(tuple, starts[:3])) == PAPER_STARTS  # continue the paper's three
    d = np.linalg.norm(starts[:, None] - starts[None], axis=-1)
    d[np.diag_indices(k)] = np.inf
    assert d.min() >= 5.0 - 1e-12
    assert len(set(map(tuple, starts))) == k
    assert (c.num_robot_particles, c.num_source_particles) == (300, 300)
    assert default_starts(k) == c.robot_starts


def test_integer_like_values_are_normalised():
    c = SLASSConfig(
        num_robots=np.int64(2),
        num_robot_particles=np.int32(10),
        sigma_z2=1,
        area=[0, 0, 150, 150],
        robot_starts=[[0, 0], [5, 0]],
        source_position=np.array([100, 100]),
    )
    assert type(c.num_robots) is int and type(c.num_robot_particles) is int
    assert type(c.sigma_z2) is float
    assert c.area == (0.0, 0.0, 150.0, 150.0) and all(type(v) is float for v in c.area)
    assert c.robot_starts == ((0.0, 0.0), (5.0, 0.0))
    assert c.source_position == (100.0, 100.0)
    hash(c)  # frozen and made of tuples: hashable


def test_frozen():
    c = SLASSConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.sigma_z2 = 1.0


def test_to_dict_json_round_trip_and_replace():
    c = SLASSConfig.paper(3, sigma_z2=0.2)
    d = json.loads(json.dumps(c.to_dict()))
    assert SLASSConfig.from_kwargs(**d) == c
    r = c.replace(d_min=3.0)
    assert r.d_min == 3.0 and r.sigma_z2 == 0.2 and c.d_min == 4.0
    with pytest.raises(ValueError, match="d_min"):
        c.replace(d_min=-1.0)
    with pytest.raises(ValueError, match="nonsense"):
        c.replace(nonsense=1)


def test_derived_arrays_are_fresh():
    c = SLASSConfig()
    a = c.starts_array
    a[0, 0] = 99.0
    assert c.starts_array[0, 0] == 0.0
    s = c.source_array
    s[0] = -1.0
    assert c.source_array[0] == 100.0
    assert c.area_diagonal == pytest.approx(150 * math.sqrt(2))


# ---------------------------------------------------------------- invalid values
INVALID = [
    # (field, value, extra kwargs)
    ("num_robots", 0, {}),
    ("num_robots", -1, {}),
    ("num_robots", 2.0, {}),
    ("num_robots", True, {}),
    ("num_robots", float("nan"), {}),
    ("num_robot_particles", 0, {}),
    ("num_robot_particles", -5, {}),
    ("num_robot_particles", 10.5, {}),
    ("num_source_particles", 0, {}),
    ("num_source_particles", -1, {}),
    ("num_source_particles", float("nan"), {}),
    ("d_min", -1.0, {}),
    ("step_length", 0.0, {}),
    ("step_length", -1.0, {}),
    ("sigma_z2", 0.0, {}),
    ("sigma_z2", -0.1, {}),
    ("range_variance_floor", 0.0, {}),
    ("sigma_c2", -0.01, {}),
    ("sigma_s2", -0.01, {}),
    ("stop_radius", -1.0, {}),
    ("alpha", 0.0, {}),
    ("alpha", -1.0, {}),
    ("resample_threshold", 1.5, {}),
    ("resample_threshold", -0.1, {}),
    ("max_cycles", 0, {}),
    ("max_cycles", 10.5, {}),
    ("belief", "kalman", {}),
    ("belief", None, {}),
    ("area", (0.0, 0.0, 0.0, 150.0), {}),  # empty
    ("area", (0.0, 0.0, 150.0, 0.0), {}),  # empty in y
    ("area", (150.0, 0.0, 0.0, 150.0), {}),  # inverted
    ("area", (0.0, 0.0, 150.0), {}),
    ("area", (0.0, 0.0, 150.0, float("inf")), {}),
    ("area", "big", {}),
    ("source_position", (200.0, 100.0), {}),  # outside the area
    ("source_position", (100.0,), {}),
    ("source_position", (float("nan"), 100.0), {}),
    ("robot_starts", ((0.0, 0.0), (0.0, 0.0)), {}),  # on each other
    ("robot_starts", ((0.0, 0.0),), {}),  # wrong count
    ("robot_starts", ((0.0, 0.0), (5.0, float("nan"))), {}),
    ("robot_starts", ((0.0, 0.0), (98.0, 98.0)), {}),  # within stop_radius of the source
    ("robot_starts", ((0.0, 0.0), (100.0, 100.0)), {}),  # on the source
    ("robot_starts", "here", {}),
    ("robot_starts", ((0.0, 0.0), (5.0, 0.0), (0.0, 5.0), (0.0, 5.0)), {"num_robots": 4}),
]
FLOAT_FIELDS = [
    "alpha0",
    "alpha",
    "sigma_z2",
    "range_variance_floor",
    "sigma_c2",
    "sigma_s2",
    "step_length",
    "stop_radius",
    "d_min",
    "resample_threshold",
    "reward_progress",
    "reward_success",
    "reward_separation",
    "reward_time",
]
INVALID += [(f, float("nan"), {}) for f in FLOAT_FIELDS]
INVALID += [(f, float("inf"), {}) for f in FLOAT_FIELDS]
INVALID += [(f, "1.0", {}) for f in ("sigma_z2", "d_min")]


@pytest.mark.parametrize("field, value, extra", INVALID, ids=lambda v: repr(v)[:30])
def test_invalid_value_raises_naming_field(field, value, extra):
    with pytest.raises(ValueError, match=re.escape(field)):
        SLASSConfig(**{field: value, **extra})
    with pytest.raises(ValueError, match=re.escape(field)):
        SLASSConfig.from_kwargs(**{field: value, **extra})


def test_robot_starts_within_custom_stop_radius():
    # a start 10 m from the source is fine with the paper's 5 m radius but not with 12 m
    starts = ((0.0, 0.0), (90.0, 100.0))
    SLASSConfig(robot_starts=starts)
    with pytest.raises(ValueError, match="robot_starts"):
        SLASSConfig(robot_starts=starts, stop_radius=12.0)


def test_unknown_field_names_rejected():
    with pytest.raises(TypeError, match="unexpected keyword argument 'num_robot'.*known fields.*num_robots"):
        SLASSConfig.from_kwargs(num_robot=2)  # typo of num_robots
    with pytest.raises(TypeError, match=r"argument 'foo' \(and 'bar'\)"):
        SLASSConfig.from_kwargs(num_robots=2, foo=1, sigma_z2=0.1, bar=2)
    with pytest.raises(ValueError, match="foo"):  # also a ValueError, as before 0.3
        SLASSConfig.from_kwargs(foo=1)


def test_every_field_has_a_name_and_valid_values_pass():
    names = SLASSConfig.field_names()
    assert "num_robots" in names and "sigma_z2" in names
    for k, est in itertools.product((1, 2, 3), ("rbpf", "two_stage")):
        c = SLASSConfig.from_kwargs(
            num_robots=k, belief=est, resample_threshold=0.0, d_min=0.0, sigma_c2=0.0, sigma_s2=0.0, stop_radius=0.0
        )
        assert c.belief == est


def test_two_stage_budget_sets_the_source_set_and_is_validated():
    from slass_env import TwoStageFilter

    base = dict(num_robots=2, belief="two_stage", num_robot_particles=7, num_source_particles=5)
    total = TwoStageFilter(SLASSConfig(**base), 0)
    per = TwoStageFilter(SLASSConfig(**base, two_stage_budget="per_hypothesis"), 0)
    assert total.source_particles.shape == (1, 35, 2)
    assert per.source_particles.shape == (1, 5, 2)
    with pytest.raises(ValueError, match="two_stage_budget"):
        SLASSConfig(**base, two_stage_budget="matched")
