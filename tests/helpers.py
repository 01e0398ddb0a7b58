"""Constants and assertions shared by the test files (``from helpers import ...``)."""

from __future__ import annotations

import numpy as np

#: Small particle counts: fast episodes whose filter still behaves like the paper's.
SMALL = {"num_robot_particles": 20, "num_source_particles": 20}

#: The paper's team sizes.
KS = (1, 2, 3)

#: A DAgger run of a few seconds (``slass train dagger`` / ``dagger-shared`` fields; add ``out``).
TINY_DAGGER = dict(
    num_robots=1,
    **SMALL,
    max_cycles=40,
    eval_num_robot_particles=20,
    eval_num_source_particles=20,
    n_eval_episodes=1,
    n_eval_random_source=1,
    demo_episodes=2,
    rounds=1,
    round_episodes=2,
    epochs=2,
    workers=1,
    net_arch=(16, 16),
    progress=False,
)


def assert_same(a, b, path="value"):
    """Bitwise / exact equality of nested step outputs (dicts, arrays, scalars)."""
    if isinstance(a, dict):
        assert isinstance(b, dict), path
        assert a.keys() == b.keys(), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), f"{path}: {type(b)} is not an ndarray"
        assert a.dtype == b.dtype and a.shape == b.shape, f"{path}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        assert np.array_equal(a, b), f"{path}: {a} != {b}"
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), f"{path}: {a!r} != {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        assert type(a) is type(b), f"{path}: type {type(a)} != {type(b)}"
        assert a == b, f"{path}: {a!r} != {b!r}"


#: Trained agents the docs report on that do not ship in the wheel (``agents/`` of the repository).
ARCHIVE = __import__("pathlib").Path(__file__).resolve().parents[1] / "agents"


def archived(name: str) -> str:
    """The path of the archived agent ``name`` (``"sac_K2"``), as ``model=`` or ``sb3:`` takes it."""
    return str(ARCHIVE / f"{name}.pt")
