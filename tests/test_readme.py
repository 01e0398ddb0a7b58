"""The README's promises: its first lines are the two commands, its Python blocks run as
written, and it points at nothing outside the repository."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S)


def test_readme_starts_with_exactly_two_commands():
    first = re.match(r"```sh\n(.*?)```", README, re.S)
    assert first, "the README must open with a sh block"
    commands = [line.split("#")[0].strip() for line in first.group(1).splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]


def test_readme_has_python_blocks():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs_as_written(index, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    res = subprocess.run(
        [sys.executable, "-c", BLOCKS[index]], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
    )
    assert res.returncode == 0, f"README block {index} failed:\n{BLOCKS[index]}\n{res.stderr[-3000:]}"
    printed = res.stdout.splitlines()
    for claim in claimed_outputs(BLOCKS[index]):  # "print(...)  # -> what it prints" is checked
        assert claim in printed, f"README block {index} claims {claim!r}; it printed {printed}"


def claimed_outputs(block: str) -> list[str]:
    """The outputs a block claims, ``print(...)  # -> OUTPUT   (a remark)``: OUTPUT, one per line."""
    return [m.group(1).strip() for m in re.finditer(r"print\(.*\)\s+# -> (.*?)(?:\s{3,}\(.*\))?$", block, re.M)]


def test_the_readme_claims_outputs_and_they_are_checked():
    assert "(64, 21) (64,)" in [c for block in BLOCKS for c in claimed_outputs(block)]


@pytest.mark.parametrize("doc", ["README.md", "docs/model.md", "CHANGELOG.md"])
def test_docs_point_at_nothing_outside_the_repository(doc):
    text = (ROOT / doc).read_text()
    assert "../" not in text and "shared/paper" not in text


def test_every_path_the_readme_names_exists():
    for path in set(
        re.findall(r"`((?:slass_env|policies|experiments|train|benchmarks|slass_cli|docs|tests)/[\w./]*)`", README)
    ):
        assert (ROOT / path.rstrip("/")).exists(), path
