"""docs/tutorial.ipynb runs as written and shows what its text says.

Every code cell runs in order in one namespace (matplotlib's Agg backend, a scratch
working directory), as a kernel would run them; the docs build executes the same
notebook (mkdocs-jupyter). Then the claims of its text are checked on what it computed:
both policies met the same seeded trial, each episode ended at the source, the drawn
particles are the belief's, and the figures hold them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "docs" / "tutorial.ipynb"
PAPER_TITLE = "RF-Based Simultaneous Localization and Source Seeking for Multi-Robot Systems"


def cells(kind: str) -> list[str]:
    nb = json.loads(NOTEBOOK.read_text())
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == kind]


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """The namespace after running every code cell of the notebook in order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    namespace: dict = {"__name__": "__main__"}
    here = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("tutorial"))
    try:
        for i, source in enumerate(cells("code")):
            exec(compile(source, f"{NOTEBOOK.name}, code cell {i}", "exec"), namespace)
    finally:
        os.chdir(here)
    yield namespace
    plt.close("all")


def test_the_notebook_is_stored_as_source():
    """No outputs in the repository: the docs build executes it (the figures cannot go stale)."""
    nb = json.loads(NOTEBOOK.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(code) >= 5
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in code)
    assert nb["metadata"]["kernelspec"]["name"] == "python3"


def test_it_cites_the_paper_and_explains_every_step():
    text = " ".join("\n".join(cells("markdown")).replace(">", " ").split())  # one line, quotes unmarked
    assert PAPER_TITLE in text and "Ke Xu, Rui Zhang, He (Henry) Chen" in text
    nb = json.loads(NOTEBOOK.read_text())["cells"]
    assert nb[0]["cell_type"] == "markdown"
    # every code cell follows a markdown cell that says what it does
    assert all(before["cell_type"] == "markdown" for before, cell in zip(nb, nb[1:]) if cell["cell_type"] == "code")


def test_both_policies_met_the_same_seeded_trial(ran):
    mi, learned = ran["records"]["MI"], ran["records"]["learned"]
    assert mi.policy["name"] == "mi" and learned.policy["name"] == "sb3"
    assert mi.seed == learned.seed == ran["SEED"]
    np.testing.assert_array_equal(mi.source_position, ran["SOURCE"])
    np.testing.assert_array_equal(learned.source_position, ran["SOURCE"])
    np.testing.assert_array_equal(mi.true_positions[0], learned.true_positions[0])
    # the same world noise and filter draws: the first update's belief is the same, bit for bit
    np.testing.assert_array_equal(mi.source_estimates[0], learned.source_estimates[0])
    # and then the policies differ: their trajectories part
    assert not np.array_equal(mi.true_positions[-1], learned.true_positions[-1])


@pytest.mark.parametrize("name", ["MI", "learned"])
def test_each_episode_ends_at_the_source(ran, name):
    rec, config = ran["records"][name], ran["config"]
    assert rec.cycles < config.max_cycles  # terminated, not truncated
    assert rec.success
    assert np.all(np.asarray(rec.distances[-1]) <= config.stop_radius)
    assert rec.source_error[-1] < 2 * config.stop_radius  # the belief found it too
    assert min(rec.source_error[:3]) > rec.source_error[-1]  # ... and did not know it at the start
    assert np.all(np.asarray(rec.min_separation[1:]) >= config.d_min - 1e-9)  # eq. (12) held


@pytest.mark.parametrize("name", ["MI", "learned"])
def test_the_drawn_particles_are_the_belief_after_each_cycle(ran, name):
    rec, shots, config = ran["records"][name], ran["beliefs"][name], ran["config"]
    assert len(shots) == rec.cycles
    m_r, m_s, k = config.num_robot_particles, config.num_source_particles, config.num_robots
    for n in (1, rec.cycles):
        shot = shots[n - 1]
        assert shot["robots"].shape == (m_r, k, 2) and shot["sources"].shape == (m_r, m_s, 2)
        w = shot["robot_weights"][:, None] * shot["source_weights"]
        assert np.isclose(w.sum(), 1.0)
        # the weighted mean of the drawn particles is the record's source estimate after cycle n
        mean = np.einsum("ij,ijd->d", w, shot["sources"])
        np.testing.assert_allclose(mean, rec.source_estimates[n], atol=1e-9)
        robots = np.einsum("i,ikd->kd", shot["robot_weights"], shot["robots"])
        np.testing.assert_allclose(robots, rec.estimated_positions[n], atol=1e-9)
    # the first cycle's belief is spread along a ring, the last one's is concentrated
    spread = [np.ptp(shots[n - 1]["sources"].reshape(-1, 2), axis=0).max() for n in (1, rec.cycles)]
    assert spread[0] > 50.0 > spread[1]


def test_the_figures_hold_the_belief_and_the_trajectories(ran):
    fig, config, records = ran["fig"], ran["config"], ran["records"]
    axes = fig.get_axes()
    assert len(axes) == 6
    n_source = config.num_robot_particles * config.num_source_particles
    for ax, (name, cycle) in zip(axes, [(p, c) for p in records for c in (1, 6, records[p].cycles)]):
        assert ax.get_title().startswith(name) and ax.get_title().endswith(f"cycle {cycle}")
        offsets = [c.get_offsets().shape[0] for c in ax.collections]
        assert offsets[0] == n_source  # every source particle
        assert offsets[1:] == [config.num_robot_particles] * config.num_robots  # each robot's cloud
        true_line = ax.get_lines()[0]
        assert len(true_line.get_xdata()) == cycle + 1  # the trajectory up to the drawn cycle
    curves = ran["fig2"].get_axes()[0].get_lines()
    assert [len(c.get_ydata()) for c in curves] == [rec.cycles + 1 for rec in records.values()]
