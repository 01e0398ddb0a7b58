"""Scripted policies: the registry, the d_min projection, flocking, random, and the MI
controller's behaviour (Fig. 1: spread first, then converge; K = 2 reaches the source)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import policies
from policies import Decision, make, run_episode
from policies.projection import project_controls, separation_ok
from slass_env import SLASSConfig
from slass_env.envs.gym_env import SLASSEnv


def _planned_ok(rec, d_min):
    """The planned positions (estimates + controls) kept d_min on every cycle: the policy said so."""
    return all(rec.planned_feasible)


# ---------------------------------------------------------------- registry
def test_registry_builds_every_scripted_policy():
    assert {"mi", "flocking", "two-stage", "random", "sb3"} <= set(policies.available())
    assert isinstance(make("mi"), policies.MIGradientPolicy)
    assert make("two-stage").requires_belief == "two_stage"
    assert make("flocking").requires_belief == "rbpf"


@pytest.mark.parametrize("name", ["nope", "MI", ""])
def test_unknown_policy_name_is_a_value_error_listing_the_known(name):
    with pytest.raises(ValueError, match="available"):
        make(name)


def test_bad_policy_options_are_value_errors():
    with pytest.raises(ValueError, match="iterations"):
        make("mi", iterations=-1)
    with pytest.raises(ValueError, match="bad options"):
        make("flocking", speed=3)
    # never rounded, a bool never a number, a string never compared, a non-finite never taken
    for option, value in [("iterations", 2.5), ("iterations", True), ("iterations", "3"), ("step_angle", np.inf),
                          ("step_angle", 0.0), ("separation_margin", "1"), ("angle_tolerance", np.nan)]:  # fmt: skip
        with pytest.raises(ValueError, match=option):
            make("mi", **{option: value})
    with pytest.raises(ValueError, match="separation_margin"):
        make("flocking", separation_margin=True)
    assert make("mi", iterations=np.int64(3)).iterations == 3 and make("mi", iterations=4.0).iterations == 4
    with pytest.raises(ValueError, match="available"):
        make(["mi"])  # not a name


def test_a_decisions_stopped_flags_are_k_bools():
    """0 / 1 flags become bools (an int 1 under ``~`` is -2, true: the stopped robot would move);
    other values and other lengths are refused, naming ``stopped``."""
    from dataclasses import replace

    cfg = SLASSConfig.paper(2)
    env = SLASSEnv(config=cfg)
    obs, _ = env.reset(seed=0)
    d = Decision.from_env(env, obs)
    assert d.stopped.dtype == bool
    as_ints = replace(d, stopped=np.array([0, 1]))
    assert as_ints.stopped.dtype == bool and as_ints.stopped.tolist() == [False, True]
    for name in ("mi", "flocking", "random"):
        a = make(name).act(as_ints)
        assert np.all(a[1] == 0.0) and np.any(a[0] != 0.0)  # the stopped robot stays, the other moves
    for bad in (np.array([0, 2]), np.array([True]), np.array([True, False, True]), ["a", "b"]):
        with pytest.raises(ValueError, match="stopped"):
            replace(d, stopped=bad)
    with pytest.raises(ValueError, match="config"):
        replace(d, config={"num_robots": 2})


# ---------------------------------------------------------------- projection
def test_projection_keeps_feasible_controls_unchanged():
    pos = np.array([[0.0, 0.0], [10.0, 0.0]])
    c = np.array([[0.0, 1.0], [0.0, 1.0]])
    out, ok = project_controls(pos, c, np.array([True, True]), 4.0, 1.0)
    assert ok and np.array_equal(out, c)


def test_projection_separates_robots_heading_into_each_other():
    pos = np.array([[0.0, 0.0], [5.0, 0.0]])
    c = np.array([[1.0, 0.0], [-1.0, 0.0]])  # would end 3 m apart
    out, ok = project_controls(pos, c, np.array([True, True]), 4.0, 1.0)
    assert ok
    assert separation_ok(pos + out, 4.0)
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0)


def test_projection_leaves_stopped_robots_still_and_reports_infeasible():
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])  # 1 m apart: no unit move restores 4 m
    c = np.array([[1.0, 0.0], [0.0, 1.0]])
    out, ok = project_controls(pos, c, np.array([True, False]), 4.0, 1.0)
    assert not ok
    assert np.array_equal(out[1], [0.0, 0.0])
    assert out[0, 0] < 0  # the moving robot backs away (maximises its separation)


# ---------------------------------------------------------------- flocking and random
def test_flocking_heads_straight_for_the_estimate():
    env = SLASSEnv(config=SLASSConfig.paper(2))
    obs, _ = env.reset(seed=3)
    pol = make("flocking")
    pol.reset(env.config, seed=0)
    for _ in range(30):
        d = pol.act(Decision.from_env(env, obs))
        robots, _ = env.belief.robot_estimate()
        source, _ = env.belief.source_estimate()
        want = (source - robots) / np.linalg.norm(source - robots, axis=1, keepdims=True)
        if pol.last_feasible and separation_ok(robots + want, env.config.d_min + pol.separation_margin):
            np.testing.assert_allclose(d, want, atol=1e-12)
        obs, *_ = env.step(d.ravel())


def test_random_policy_is_seeded():
    cfg = SLASSConfig.paper(2, max_cycles=20)
    a = run_episode(cfg, make("random"), seed=5)
    b = run_episode(cfg, make("random"), seed=5)
    c = run_episode(cfg, make("random"), seed=6)
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))
    assert not np.array_equal(np.array(a.true_positions), np.array(c.true_positions))


# ---------------------------------------------------------------- the MI controller
def _max_separation(rec, cycles):
    """The team's spread: the largest robot-robot distance over the first ``cycles`` cycles."""
    pos = np.array(rec.true_positions[: cycles + 1])  # (T, K, 2)
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    return float(d.max())


@pytest.mark.parametrize("k", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_mi_spreads_first_then_converges_and_keeps_d_min(k):
    cfg = SLASSConfig.paper(k)
    rec = run_episode(cfg, make("mi"), seed=0)
    flock = run_episode(cfg, make("flocking"), seed=0)
    # Fig. 1: the robots spread out early (flocking stays bunched), then converge on the source
    assert _max_separation(rec, 60) > 2.5 * _max_separation(flock, 60)
    assert rec.success, f"K={k} MI did not reach the source in {rec.cycles} cycles"
    final = np.array(rec.true_positions[-1])
    assert np.max(np.linalg.norm(final - np.array(cfg.source_position), axis=1)) <= cfg.stop_radius
    assert _planned_ok(rec, cfg.d_min)  # eq. 12 held for the planned positions on every cycle


@pytest.mark.slow
def test_mi_k2_reaches_the_source_in_most_seeded_trials():
    cfg = SLASSConfig.paper(2)
    recs = [run_episode(cfg, make("mi"), seed=s) for s in range(5)]
    successes = sum(r.success for r in recs)
    assert successes >= 4, [(r.success, r.cycles) for r in recs]
    assert all(_planned_ok(r, cfg.d_min) for r in recs)


def test_two_stage_policy_runs_on_the_two_stage_belief():
    cfg = SLASSConfig.paper(2, max_cycles=40)
    env = SLASSEnv(config=cfg.replace(belief="two_stage"))
    rec = run_episode(cfg, make("two-stage"), seed=1, env=env)
    assert type(env.belief).__name__ == "TwoStageFilter"
    assert rec.cycles == 40 and _planned_ok(rec, cfg.d_min)


def test_stopped_robots_get_zero_controls():
    cfg = SLASSConfig(
        num_robots=2,
        robot_starts=((106.5, 100.0), (100.0, 115.0)),
        num_robot_particles=20,
        num_source_particles=50,
        max_cycles=30,
    )
    env = SLASSEnv(config=cfg)
    obs, _ = env.reset(seed=0)
    pol = make("mi")
    pol.reset(cfg, seed=0)
    for _ in range(5):  # drive robot 0 onto the source until the stop rule holds it
        if env.stopped[0]:
            break
        obs, *_ = env.step(np.array([-1.0, 0.0, 0.0, 0.0], dtype=np.float32))
    assert env.stopped[0] and not env.stopped[1]
    d = pol.act(Decision.from_env(env, obs))
    assert np.array_equal(d[0], [0.0, 0.0]) and np.linalg.norm(d[1]) > 0.99


# ---------------------------------------------------------------- decision times
class _CompilingRandom(policies.random_policy.RandomPolicy):
    """The random policy, whose first decision in a process takes 0.3 s (as a numba compile does)."""

    name = "compiling-random"
    compiled = False
    calls = 0

    def _act(self, decision):
        type(self).calls += 1
        if not type(self).compiled:
            time.sleep(0.3)
            type(self).compiled = True
        return super()._act(decision)


def test_decision_times_leave_out_the_first_call_and_the_episodes_are_the_same():
    cfg = SLASSConfig.paper(2, max_cycles=15, num_robot_particles=20, num_source_particles=20)
    first = run_episode(cfg, _CompilingRandom(), seed=3)
    calls = _CompilingRandom.calls
    assert calls == first.cycles + 1  # one untimed decision before the timed ones
    assert max(first.decision_time) < 0.1
    again = run_episode(cfg, _CompilingRandom(), seed=3)  # the process has decided for it: no extra call
    assert _CompilingRandom.calls - calls == again.cycles
    assert np.array_equal(np.array(first.true_positions), np.array(again.true_positions))
    reference = run_episode(cfg, make("random"), seed=3)  # the random policy's own episode, bit for bit
    assert np.array_equal(np.array(first.true_positions), np.array(reference.true_positions))
