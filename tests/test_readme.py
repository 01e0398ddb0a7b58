"""The README's and the docs' promises: the README opens with the two commands and stays
short, every Python block of the README and of every docs page runs as written (and prints
what it says it prints), every path they name exists, and they point at nothing outside the
repository. A docs block that includes a file (``--8<-- "examples/..."``) shows a tested
example: the example runs in its own test (tests/integrations/)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))
PAGES = ["README.md", *DOCS]


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, re.S)


#: (page, index, code) of every Python block that runs (file includes excepted)
BLOCKS = [
    (page, i, code)
    for page in PAGES
    for i, code in enumerate(python_blocks((ROOT / page).read_text()))
    if not code.lstrip().startswith("--8<--")
]


def test_readme_starts_with_exactly_two_commands():
    first = re.match(r"```sh\n(.*?)```", README, re.S)
    assert first, "the README must open with a sh block"
    commands = [line.split("#")[0].strip() for line in first.group(1).splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]


def test_the_readme_is_a_front_door():
    assert len(README.splitlines()) <= 200 and len(python_blocks(README)) >= 1


def test_the_docs_have_python_blocks():
    assert len(BLOCKS) >= 6


@pytest.mark.parametrize("page, index, code", BLOCKS, ids=[f"{p}#{i}" for p, i, _ in BLOCKS])
def test_a_python_block_runs_as_written(page, index, code, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
    )
    assert res.returncode == 0, f"{page} block {index} failed:\n{code}\n{res.stderr[-3000:]}"
    printed = res.stdout.splitlines()
    for claim in claimed_outputs(code):  # "print(...)  # -> what it prints" is checked
        assert claim in printed, f"{page} block {index} claims {claim!r}; it printed {printed}"


def claimed_outputs(block: str) -> list[str]:
    """The outputs a block claims, ``print(...)  # -> OUTPUT   (a remark)``: OUTPUT, one per line."""
    return [m.group(1).strip() for m in re.finditer(r"print\(.*\)\s+# -> (.*?)(?:\s{3,}\(.*\))?$", block, re.M)]


def test_the_docs_claim_outputs_and_they_are_checked():
    assert "(64, 21) (64,)" in [c for _, _, code in BLOCKS for c in claimed_outputs(code)]


def test_included_files_exist():
    for page in PAGES:
        for path in re.findall(r'--8<-- "([^"]+)"', (ROOT / page).read_text()):
            assert (ROOT / path).is_file(), (page, path)


@pytest.mark.parametrize("doc", [*PAGES, "CHANGELOG.md"])
def test_docs_point_at_nothing_outside_the_repository(doc):
    text = (ROOT / doc).read_text()
    assert "../" not in text and "shared/paper" not in text


@pytest.mark.parametrize("doc", PAGES)
def test_every_path_a_page_names_exists(doc):
    text = (ROOT / doc).read_text()
    pattern = r"`((?:slass_env|policies|slass_lab|train|docs|tests|examples|agents)/[\w./-]*)`"
    for path in set(re.findall(pattern, text)):
        if "*" in path:
            continue
        assert (ROOT / path.rstrip("/")).exists(), (doc, path)
