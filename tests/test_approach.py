"""Large teams: the stop radius for K robots and the approach slots (policies/approach.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policies import make
from policies.approach import approach_directions, near_the_zone, random_arrival_capacity, slots_needed
from policies.rollout import run_episode
from slass_env import SLASSConfig
from slass_env.model.scenario import PAPER_STOP_RADIUS, SLOT_SLACK, default_stop_radius, slot_ring_radius


@pytest.mark.parametrize("k", range(1, 13))
def test_default_stop_ring_holds_the_team_d_min_apart(k):
    r = default_stop_radius(k)
    assert r >= PAPER_STOP_RADIUS
    rho = slot_ring_radius(r, 1.0)
    if k >= 2:  # K equally spaced slots on the ring are d_min + slack apart
        assert 2 * rho * math.sin(math.pi / k) >= 4.0 + SLOT_SLACK - 0.01
    if r > PAPER_STOP_RADIUS:  # and it is the smallest such radius (to the rounding)
        assert 2 * (rho - 0.02) * math.sin(math.pi / k) < 4.0 + SLOT_SLACK


def test_paper_teams_keep_the_papers_radius_and_replace_follows_k():
    for k in range(1, 7):
        assert SLASSConfig(num_robots=k).stop_radius == 5.0
    c10 = SLASSConfig(num_robots=10)
    assert c10.stop_radius == default_stop_radius(10) == 7.78
    assert SLASSConfig(num_robots=3).replace(num_robots=10).stop_radius == 7.78
    assert c10.replace(num_robots=2).stop_radius == 5.0
    assert SLASSConfig(num_robots=10, stop_radius=5.0).replace(max_cycles=9).stop_radius == 5.0  # explicit stays
    assert SLASSConfig(num_robots=7).replace(d_min=2.0).stop_radius == 5.0  # follows d_min
    with pytest.raises(ValueError, match="stop_radius"):
        SLASSConfig(num_robots=10, stop_radius=-1.0)


def _free_heading_exists(parked: np.ndarray, delta: float) -> bool:
    grid = np.linspace(-np.pi, np.pi, 4_000, endpoint=False)
    gap = np.abs(np.angle(np.exp(1j * (grid[:, None] - parked[None, :]))))
    return bool(np.any(np.all(gap >= delta, axis=1)))


def test_random_arrival_capacity_is_a_guarantee_and_tight():
    rng = np.random.default_rng(0)
    for stop_radius in (5.0, 6.38, 7.78):
        cap = random_arrival_capacity(stop_radius, 4.0, 1.0)
        rho = slot_ring_radius(stop_radius, 1.0)
        delta = 2 * math.asin(4.0 / (2 * rho))
        for _ in range(60):  # any cap - 1 parked robots (d_min apart) leave a heading for one more
            parked = [rng.uniform(-np.pi, np.pi)]
            while len(parked) < cap - 1:
                a = rng.uniform(-np.pi, np.pi)
                if np.all(np.abs(np.angle(np.exp(1j * (a - np.array(parked))))) >= delta):
                    parked.append(a)
            assert _free_heading_exists(np.array(parked), delta)
        # cap robots parked just under 2 delta apart can leave no heading (the jam), when they fit
        jam = np.arange(cap) * (2 * delta - 1e-3)
        if cap * (2 * delta - 1e-3) >= 2 * np.pi - (2 * delta - 1e-3):
            assert not _free_heading_exists(jam, delta)
    assert random_arrival_capacity(5.0, 4.0, 1.0) == 4
    assert not slots_needed(3, 5.0, 4.0, 1.0) and slots_needed(5, 5.0, 4.0, 1.0)


def test_nobody_takes_a_slot_while_the_source_is_uncertain_or_far():
    robots = np.array([[8.0, 0.0], [0.0, 8.0], [40.0, 40.0]])
    d, zone = approach_directions(robots, np.zeros(2), 4.0, np.zeros(3, bool), 5.0, 4.0, 1.0)
    assert not zone.any() and not d.any()
    d, zone = approach_directions(robots, np.zeros(2), 1.0, np.zeros(3, bool), 5.0, 4.0, 1.0)
    assert zone.tolist() == [True, True, False] and not d[2].any()
    assert np.allclose(np.linalg.norm(d[:2], axis=1), 1.0)


def test_movers_take_distinct_free_slots_and_go_round_outside_the_disc():
    stopped = np.array([True, False, False, False, False, False])
    rho = slot_ring_radius(5.0, 1.0)
    robots = np.array(
        [
            [rho, 0.0],  # stopped: holds the slot at angle 0 (the phase)
            [9.5, 0.3],  # in front of the stopped robot's slot: must go round
            [9.0 * math.cos(1.04), 9.0 * math.sin(1.04)],  # in front of the free slot at 60 degrees
            [60.0, 60.0],
            [9.0 * math.cos(-1.1), 9.0 * math.sin(-1.1)],
            [-60.0, 0.0],
        ]
    )
    d, zone = approach_directions(robots, np.zeros(2), 0.5, stopped, 5.0, 4.0, 1.0)
    assert zone.tolist() == [False, True, True, False, True, False]
    # robot 2 is in front of its slot: straight in, toward the slot point
    slot2 = rho * np.array([math.cos(np.pi / 3), math.sin(np.pi / 3)])
    want = (slot2 - robots[2]) / np.linalg.norm(slot2 - robots[2])
    assert np.allclose(d[2], want)
    # robot 1 cannot enter at angle 0 (held) nor at 60 degrees (robot 2 is nearer it): it
    # moves along the ring, not inward: its next position is no closer to the source than d_min + R
    nxt = robots[1] + d[1]
    assert np.hypot(*nxt) >= 5.0 + 4.0 - 0.6
    assert abs(math.atan2(nxt[1], nxt[0])) > abs(math.atan2(robots[1][1], robots[1][0]))
    # robot 4 heads for the slot at -60 degrees, which nobody else takes
    nxt4 = robots[4] + d[4]
    assert math.atan2(nxt4[1], nxt4[0]) > -1.1 - 1e-9


def test_stopped_robots_hold_the_slots_nearest_them():
    k = 5
    slots = 2 * np.pi * np.arange(k) / k
    rho = slot_ring_radius(5.0, 1.0)
    stopped = np.array([True, True, True, True, False])
    robots = np.zeros((k, 2))
    robots[:4] = rho * np.stack([np.cos(slots[:4] + 0.05), np.sin(slots[:4] + 0.05)], axis=1)
    robots[4] = 9.0 * np.array([math.cos(slots[4] + 0.05), math.sin(slots[4] + 0.05)])
    d, zone = approach_directions(robots, np.zeros(2), 0.5, stopped, 5.0, 4.0, 1.0)
    assert zone.tolist() == [False] * 4 + [True]
    assert not d[:4].any()
    nxt = robots[4] + d[4]
    assert np.hypot(*nxt) < np.hypot(*robots[4])  # the last free slot is in front of it: in


@pytest.mark.parametrize("k", [7, 10])
def test_mi_teams_beyond_the_paper_reach_the_source(k):
    """Teams of 7 and 10 reach the source with MI: the stop radius grows beyond K = 6 and the
    robots take approach slots (K >= 5 on the 5 m ring); before both, K = 8 and 10 jammed in
    every trial (docs/study-team-size.md)."""
    cfg = SLASSConfig(num_robots=k, num_robot_particles=100, num_source_particles=100)
    rec = run_episode(cfg, make("mi"), seed=3)
    assert rec.success
    assert np.max(rec.distances[-1]) <= cfg.stop_radius


def _ring_point(angle, radius):
    return radius * np.array([math.cos(angle), math.sin(angle)])


def test_slot_phase_fits_every_stopped_robot_not_the_lowest_index():
    """K = 10: robot 5 stopped first at bearing 0, robot 2 later at its slot (36 degrees),
    5 degrees off. The slots must not follow robot 2 alone because its index is lower: a
    mover then enters 31 degrees from robot 5, 4.02 m from it (d_min 4, the slots are 4.5 m
    apart); fitted to both it keeps 4.19 m, and relabelling the robots changes nothing."""
    k = 10
    radius = default_stop_radius(k)
    rho = slot_ring_radius(radius, 1.0)
    far = np.radians([-70, -150, 150, 110, 200, 250, 280, -20])

    def entry(first, second):
        robots = np.zeros((k, 2))
        stopped = np.zeros(k, dtype=bool)
        robots[first], robots[second] = _ring_point(0.0, rho), _ring_point(math.radians(41), rho)
        stopped[[first, second]] = True
        movers = [i for i in range(k) if not stopped[i]]
        for i, a in zip(movers, far):
            robots[i] = _ring_point(a, radius + 4.0)
        mover = movers[-1]  # comes in at -20 degrees
        for _ in range(40):
            d, zone = approach_directions(robots, np.zeros(2), 0.5, stopped, radius, 4.0, 1.0)
            assert zone[mover]
            robots[mover] = robots[mover] + d[mover]
            if np.hypot(*robots[mover]) <= radius:
                return robots[mover], np.hypot(*(robots[mover] - robots[first]))
        raise AssertionError("the mover never entered")

    p_a, gap_a = entry(5, 2)
    p_b, gap_b = entry(2, 5)
    assert gap_a >= 4.15 and gap_b >= 4.15
    np.testing.assert_allclose(p_a, p_b, atol=1e-9)


def test_near_the_zone_never_misses_a_robot_in_the_zone():
    """The cheap pre-test: whenever approach_directions puts a robot in its zone, near_the_zone
    is True (robots drawn around the zone's edge, some stopped, spreads either side of d_min)."""
    rng = np.random.default_rng(0)
    source = np.array([70.0, 80.0])
    edge = 5.0 + 4.0 + 2.0
    hits = 0
    for _ in range(2000):
        k = int(rng.integers(1, 7))
        angle = rng.uniform(0, 2 * np.pi, k)
        radius = edge + rng.normal(0, 0.5, k)
        robots = source + radius[:, None] * np.c_[np.cos(angle), np.sin(angle)]
        stopped = rng.random(k) < 0.3
        spread = float(rng.choice([1.0, 3.99, 4.0, 6.0]))
        _, in_zone = approach_directions(robots, source, spread, stopped, 5.0, 4.0, 1.0)
        near = near_the_zone(robots, source, spread, stopped, 5.0, 4.0, 1.0)
        assert near or not in_zone.any()
        hits += int(in_zone.any())
        if spread >= 4.0 or stopped.all():
            assert not in_zone.any()
    assert hits > 200
