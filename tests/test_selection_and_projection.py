"""The shared building blocks of the controllers: deterministic systematic selection
(:mod:`slass_env.belief.resampling`) and the normalise -> project (eq. 12) -> scale step
(:mod:`policies.projection`)."""

from __future__ import annotations

import numpy as np
import pytest

from policies.projection import feasible_directions, project_controls, separation_ok
from slass_env.belief.resampling import systematic_picks, systematic_resample, systematic_select


def _weights(seed: int, m: int = 57) -> np.ndarray:
    w = np.random.default_rng(seed).random(m) ** 4
    w[::7] = 0.0
    return w / w.sum()


@pytest.mark.parametrize("seed", range(5))
def test_fixed_offset_picks_are_the_systematic_resampling_sweep(seed):
    w = _weights(seed)
    u = np.random.default_rng(seed).random()
    np.testing.assert_array_equal(systematic_picks(w, w.size, u), systematic_resample(w, np.random.default_rng(seed)))


@pytest.mark.parametrize("n", [1, 10, 57, 400])
def test_select_counts_are_the_weights_rounded(n):
    w = _weights(n)
    idx, counts = systematic_select(w, n)
    assert counts.sum() == n and np.all(np.diff(idx) > 0) and np.all(w[idx] > 0)
    full = np.zeros(w.size)
    full[idx] = counts
    assert np.all(np.abs(full - n * w) < 1.0 + 1e-9)


def test_picks_work_on_rows_and_unnormalised_weights():
    w = np.stack([_weights(s) for s in range(4)]).reshape(2, 2, -1)
    picks = systematic_picks(4.0 * w, 30, normalise=True)  # a power-of-two scale is exact
    assert picks.shape == (2, 2, 30)
    for i in range(2):
        for j in range(2):
            np.testing.assert_array_equal(picks[i, j], systematic_picks(w[i, j], 30, normalise=True))
    with pytest.raises(ValueError, match="offset"):
        systematic_picks(w[0, 0], 3, offset=1.0)


def test_feasible_directions_are_unit_projected_actions():
    pos = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 20.0]])
    desired = np.array([[3.0, 0.0], [-0.2, 0.0], [0.0, 0.0]])  # robots 0, 1 head into each other
    moving = np.array([True, True, False])
    controls, ok = feasible_directions(pos, desired, moving, 4.0, 2.0, margin=0.5, as_controls=True)
    actions, ok2 = feasible_directions(pos, desired, moving, 4.0, 2.0, margin=0.5)
    assert ok and ok2 and separation_ok(pos + controls, 4.0)
    np.testing.assert_array_equal(actions, controls / 2.0)
    np.testing.assert_allclose(np.linalg.norm(actions[:2], axis=1), 1.0)
    assert np.array_equal(actions[2], [0.0, 0.0])
    scaled = 2.0 * desired / np.maximum(np.linalg.norm(desired, axis=1, keepdims=True), 1e-300)
    expected, _ = project_controls(pos, scaled, moving, 4.0, 2.0, margin=0.5)
    np.testing.assert_array_equal(controls, expected)
