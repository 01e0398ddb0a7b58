"""The declared dependency bounds are the ones CI tests: every pin of .ci/constraints-lowest.txt
(the lowest-versions job) is the lower bound pyproject.toml declares, and every direct
dependency (and the rl extra's) has one there. Integration extras have their own venvs."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: torch's lowest allowed release has only CUDA builds on PyPI: the job takes the CPU wheel on disk
EXCEPTIONS = {"torch"}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def lower_bounds() -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    out = {}
    for req in project["dependencies"] + project["optional-dependencies"]["rl"]:
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)(?:\[[^\]]*\])?>=([0-9.]+)(?:,.*)?", req.replace(" ", ""))
        assert m, f"{req!r}: every direct dependency has a lower bound (>=)"
        out[_norm(m.group(1))] = m.group(2)
    return out


def lowest_pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / ".ci" / "constraints-lowest.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[_norm(name)] = version
    return pins


def _release(v: str) -> tuple[int, ...]:
    parts = [int(p) for p in v.split(".")]
    return tuple(parts + [0] * (3 - len(parts)))


def test_the_lowest_job_pins_every_lower_bound():
    bounds, pins = lower_bounds(), lowest_pins()
    assert set(bounds) == set(pins)
    for name, bound in bounds.items():
        if name in EXCEPTIONS:
            assert _release(pins[name]) >= _release(bound), name
        else:
            assert _release(pins[name]) == _release(bound), (name, bound, pins[name])


def test_gymnasium_bound_admits_the_autoreset_modes_the_vector_env_imports():
    assert _release(lower_bounds()["gymnasium"]) >= (1, 1, 0)  # gymnasium.vector.AutoresetMode is new in 1.1
