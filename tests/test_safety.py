"""The separation chance constraint (``SLASSConfig(separation="chance")``): the safety filter's
guarantee on constructed particle clouds, eq. (12)'s projection as its special case, one code
path for every policy's decision (the env step), the paper's mode untouched, seeded episodes,
the config's errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import policies
import slass_env
from policies.projection import project_controls
from policies.rollout import run_episode
from slass_env import SLASSConfig
from slass_env.task import batched_core
from slass_env.task.safety import SafetyFilter, pair_risks

SMALL = dict(num_robot_particles=40, num_source_particles=20, max_cycles=25)


def brute_force_risks(particles, weights, controls, d):
    """The weighted share of particles in which each pair ends closer than ``d`` (loops)."""
    m, k, _ = particles.shape
    out = np.zeros((k, k))
    for a in range(k):
        for b in range(k):
            if a != b:
                for i in range(m):
                    gap = (particles[i, a] + controls[a]) - (particles[i, b] + controls[b])
                    out[a, b] += weights[i] * (np.hypot(gap[0], gap[1]) < d)
    return out


def cloud(rng, centres, spread, m=60):
    """Joint particles (M, K, 2) about ``centres (K, 2)`` and random normalised weights."""
    p = centres[None] + spread * rng.standard_normal((m, *centres.shape))
    w = rng.random(m) + 0.1
    return p, w / w.sum()


def toward(centres, point, step=1.0):
    d = point[None] - centres
    return step * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_pair_risks_are_the_weighted_share_of_close_particles():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [4.2, 0.5], [2.0, 3.9]])
    p, w = cloud(rng, centres, 0.4)
    c = toward(centres, np.array([2.0, 1.0]))
    np.testing.assert_allclose(pair_risks(p, w, c, np.full((3, 3), 4.0), 0.0), brute_force_risks(p, w, c, 4.0))


@pytest.mark.parametrize("seed", range(8))
def test_after_the_filter_every_pair_is_within_the_risk(seed):
    """Five robots on a ring, each heading for its neighbour, through a cloud of their
    positions; two already stopped. They start at least 4.5 m apart and the cloud is tight, so
    holding every robot is safe: a safe choice exists, and the filter must find one."""
    rng = np.random.default_rng(seed)
    k = 5
    angles = 2 * np.pi * np.arange(k) / k + rng.uniform(-0.03, 0.03, k)
    centres = np.stack([np.cos(angles), np.sin(angles)], 1) * rng.uniform(4.0, 4.2, (k, 1))
    assert min(np.hypot(*(centres[a] - centres[b])) for a in range(k) for b in range(a)) >= 4.5
    p, w = cloud(rng, centres, rng.uniform(0.05, 0.15))
    stopped = np.zeros(k, dtype=bool)
    stopped[rng.choice(k, 2, replace=False)] = True
    proposed = np.array([toward(centres[i : i + 1], centres[(i + 1) % k])[0] for i in range(k)])
    delta = 0.05
    f = SafetyFilter(4.0, 1.0, delta)
    before = brute_force_risks(p, w, np.where(stopped[:, None], 0.0, proposed), 4.0).max()
    c, report = f.filter(p, w, proposed, stopped)
    after = brute_force_risks(p, w, c, 4.0)
    assert np.all(c[stopped] == 0.0)
    moved = np.linalg.norm(c, axis=1)
    assert np.all(np.isclose(moved, 1.0) | (moved == 0.0))  # a full step or a hold
    assert report.feasible == (after.max() <= delta)
    assert report.feasible and after.max() <= delta
    assert before > delta and report.adjusted >= 1  # they were on a collision course
    assert report.risk == pytest.approx(after.max()) and report.risk_proposed == pytest.approx(before)


def test_safe_proposals_are_kept_bit_for_bit():
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 20.0]])
    p, w = cloud(rng, centres, 0.3)
    proposed = toward(centres, np.array([30.0, 30.0]))
    c, report = SafetyFilter(4.0, 1.0, 0.01, 0.025, 0.5).filter(p, w, proposed, np.zeros(3, dtype=bool))
    assert np.array_equal(c, proposed) and report.adjusted == 0 and report.feasible


def test_a_robot_that_cannot_pass_a_stopped_one_holds():
    """Robot 1 stands 4.6 m in front of robot 0 (stopped) with robots 2, 3 parked at its sides:
    no heading within 90 degrees of its own keeps 1 % risk, so it waits."""
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0.0], [0.0, 4.8], [-4.5, 5.2], [4.5, 5.2]])
    p, w = cloud(rng, centres, 0.05, m=80)
    proposed = np.array([[0.0, 0.0], [0.0, -1.0], [0.0, 0.0], [0.0, 0.0]])
    stopped = np.array([True, False, True, True])
    c, report = SafetyFilter(4.0, 1.0, 0.01).filter(p, w, proposed, stopped)
    assert np.array_equal(c[1], [0.0, 0.0]) and report.held == 1 and report.feasible


@pytest.mark.parametrize("seed", range(10))
def test_the_chunked_search_makes_the_reference_choices(seed):
    """SafetyFilter's search by chunks of headings against its exhaustive reference, on crowded
    clouds with noise and margin, centralised and decentralised (unheard robots)."""
    rng = np.random.default_rng(100 + seed)
    k = int(rng.integers(3, 7))
    centres = rng.uniform(0, 9, (k, 2))
    p, w = cloud(rng, centres, rng.uniform(0.05, 0.4))
    stopped = rng.random(k) < 0.3
    proposed = toward(centres, rng.uniform(0, 9, 2) + 0.01)
    proposed[rng.random(k) < 0.15] = 0.0
    fast, ref = (SafetyFilter(4.0, 1.0, 0.02, 0.025, 0.5, exhaustive=e) for e in (False, True))
    a, ra = fast.filter(p, w, proposed, stopped)
    b, rb = ref.filter(p, w, proposed, stopped)
    assert np.array_equal(a, b) and ra == rb
    views = np.stack([cloud(rng, centres, 0.3)[0] for _ in range(k)])
    ws = np.full((k, views.shape[1]), 1.0 / views.shape[1])
    heard = rng.random((k, k)) < 0.6
    known = rng.random((k, k)) < 0.2
    a, ra = fast.filter_own(views, ws, proposed, stopped, heard, known)
    b, rb = ref.filter_own(views, ws, proposed, stopped, heard, known)
    assert np.array_equal(a, b) and ra == rb


@pytest.mark.parametrize("seed", range(12))
def test_eq_12_projection_is_the_special_case_of_a_point_mass_belief(seed):
    """One particle at the estimate, no control noise, no margin, delta = 0, no hold:
    the filter's controls are project_controls' (margin 0)."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 6))
    positions = rng.uniform(0, 12, (k, 2))
    moving = rng.random(k) < 0.8
    proposed = toward(positions, rng.uniform(0, 12, 2) + 0.01)
    expected, feasible = project_controls(positions, proposed, moving, 4.0, 1.0, margin=0.0, backend="numpy")
    f = SafetyFilter(4.0, 1.0, 0.0, allow_hold=False)
    got, report = f.filter(positions[None], np.ones(1), proposed, ~moving)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert report.feasible == feasible


def test_decentralised_a_lost_link_widens_the_constraint():
    """Robot 0's belief puts robot 1 6.2 m ahead: heard (its zero control known), a step toward
    it keeps d_min + margin; not heard (it may have moved a step), d_min grows by step_length and
    robot 0 turns away."""
    k = 2
    centres = np.array([[0.0, 0.0], [0.0, 6.2]])
    p = np.broadcast_to(centres, (k, 1, k, 2)).copy()
    w = np.ones((k, 1))
    proposed = np.array([[0.0, 1.0], [0.0, 0.0]])
    stopped = np.zeros(k, dtype=bool)
    f = SafetyFilter(4.0, 1.0, 0.01, margin=0.5)
    heard = np.ones((k, k), dtype=bool)
    c, report = f.filter_own(p, w, proposed, stopped, heard, np.zeros((k, k), dtype=bool))
    assert np.array_equal(c, proposed) and report.adjusted == 0
    c, report = f.filter_own(p, w, proposed, stopped, np.eye(k, dtype=bool), np.zeros((k, k), dtype=bool))
    assert not np.array_equal(c[0], proposed[0]) and report.adjusted == 1
    assert np.hypot(*(centres[0] + c[0] - centres[1])) >= 4.0 + 0.5 + 1.0 and c[0, 1] > 0  # still ahead


class _Counting:
    """Wraps SafetyFilter.filter / filter_own to count the env's calls."""

    def __init__(self, monkeypatch):
        self.calls = 0
        for name in ("filter", "filter_own"):
            original = getattr(batched_core.SafetyFilter, name)

            def wrapped(this, *args, _original=original, **kw):
                self.calls += 1
                return _original(this, *args, **kw)

            monkeypatch.setattr(batched_core.SafetyFilter, name, wrapped)


@pytest.mark.parametrize("name", ["mi", "flocking", "two-stage", "random", "learned"])
def test_every_policy_decision_goes_through_the_filter(name, monkeypatch):
    if name == "learned":
        pytest.importorskip("torch")
    counter = _Counting(monkeypatch)
    policy = policies.make(name, num_robots=2) if name == "learned" else policies.make(name)
    cfg = SLASSConfig(num_robots=2, separation="chance", **SMALL)
    rec = run_episode(cfg, policy, seed=4)
    assert counter.calls == rec.cycles > 0


def test_a_raw_env_action_goes_through_the_filter(monkeypatch):
    """A robot driven straight into a stopped one (an RL agent's raw action) is stopped short."""
    counter = _Counting(monkeypatch)
    starts = ((60.0, 50.0), (60.0, 58.0))
    env = gym.make("SLASS-v0", num_robots=2, robot_starts=starts, separation="chance", **SMALL)
    env.reset(seed=0)
    for _ in range(6):
        _, _, _, _, info = env.step(np.array([0.0, 1.0, 0.0, -1.0], dtype=np.float32))  # head on
        assert info["min_separation"] >= 4.0
    assert counter.calls == 6 and info["safety_adjusted"] >= 1
    paper = gym.make("SLASS-v0", num_robots=2, robot_starts=starts, **SMALL)
    paper.reset(seed=0)
    for _ in range(6):
        _, _, _, _, info = paper.step(np.array([0.0, 1.0, 0.0, -1.0], dtype=np.float32))
    assert info["min_separation"] < 4.0 and info["safety_adjusted"] == 0  # the paper's env applies them


def test_the_paper_mode_is_the_default_and_never_filters(monkeypatch):
    counter = _Counting(monkeypatch)
    cfg = SLASSConfig(num_robots=3, **SMALL)
    assert cfg.separation == "paper"
    run_episode(cfg, policies.make("flocking"), seed=1)
    assert counter.calls == 0


def test_chance_episodes_are_seeded():
    cfg = SLASSConfig(num_robots=3, separation="chance", **SMALL)
    a = run_episode(cfg, policies.make("mi"), seed=9)
    b = run_episode(cfg, policies.make("mi"), seed=9)
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions))
    assert a.safety_adjusted == b.safety_adjusted


def test_decentralised_env_filters_on_each_robots_own_belief(monkeypatch):
    counter = _Counting(monkeypatch)
    cfg = SLASSConfig(num_robots=3, separation="chance", decentralised=True, message_dropout=0.3, **SMALL)
    rec = run_episode(cfg, policies.make("flocking"), seed=2)
    assert counter.calls == rec.cycles


@pytest.mark.parametrize(
    "field, value",
    [
        ("separation", "truth"),
        ("separation", 1),
        ("separation_risk", 0.0),
        ("separation_risk", 1.0),
        ("separation_risk", "small"),
        ("separation_margin", -0.1),
        ("separation_margin", float("nan")),
    ],
)
def test_bad_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SLASSConfig(**{field: value})


def test_the_stop_radius_follows_the_separation_mode():
    """Room for d_min + 1.5 m between neighbouring slots under the chance constraint."""
    assert SLASSConfig(num_robots=6).stop_radius == 5.0
    assert SLASSConfig(num_robots=6, separation="chance").stop_radius == 6.0
    assert SLASSConfig(num_robots=10).replace(separation="chance").stop_radius == 9.4
    assert SLASSConfig(num_robots=10, separation="chance").replace(separation="paper").stop_radius == 7.78
    assert SLASSConfig(num_robots=6, separation="chance", stop_radius=5.0).stop_radius == 5.0


def test_d_min_zero_keeps_every_control():
    """d_min = 0 and no margin (a config the paper's mode accepts): no pair can end closer, nothing changes."""
    cfg = SLASSConfig(num_robots=3, d_min=0.0, separation="chance", separation_margin=0.0, **SMALL)
    rec = run_episode(cfg, policies.make("flocking"), seed=0)
    assert rec.safety_adjusted == 0


def test_the_filter_refuses_bad_arguments():
    with pytest.raises(ValueError, match="delta"):
        SafetyFilter(4.0, 1.0, 1.5)
    with pytest.raises(ValueError, match="d_min"):
        SafetyFilter(-1.0, 1.0, 0.01)
    with pytest.raises(ValueError, match="step_length"):
        SafetyFilter(4.0, 0.0, 0.01)
    with pytest.raises(ValueError, match="margin"):
        SafetyFilter(4.0, 1.0, 0.01, margin=-1.0)


def test_the_vector_env_filters_every_env(monkeypatch):
    counter = _Counting(monkeypatch)
    venv = slass_env.SLASSVectorEnv(num_envs=3, num_robots=2, separation="chance", **SMALL)
    venv.reset(seed=0)
    for _ in range(4):
        _, _, _, _, info = venv.step(np.ones((3, 4), dtype=np.float32))
    assert counter.calls == 12 and info["safety_feasible"].dtype == np.bool_ and info["safety_risk"].shape == (3,)


def test_one_robot_has_no_pair_and_the_same_episode():
    """K = 1: nothing to keep apart; the chance mode's episode is the paper's, bit for bit."""
    a = run_episode(SLASSConfig(num_robots=1, **SMALL), policies.make("mi"), seed=3)
    b = run_episode(SLASSConfig(num_robots=1, separation="chance", **SMALL), policies.make("mi"), seed=3)
    assert np.array_equal(np.array(a.true_positions), np.array(b.true_positions)) and b.safety_adjusted == 0
