"""The floors of the house, enforced: no module imports a higher floor (function-level
imports count), siblings on one floor do not import each other, and there are no cycles.

Floors, bottom first (docs/architecture.md shows the same table):

====  =======================================================================
0     ``slass_env.model`` (and the stdlib-only ``slass_env.argtypes``, ``slass_env.parallel``, ``slass_env._version``)
1     ``slass_env.belief``
2     ``slass_env.task``
3     ``slass_env.envs`` and the ``slass_env`` package itself (it registers the envs)
4     ``policies``, ``slass_env.integrations`` (adapters for other RL libraries; siblings)
5     ``slass_lab.experiments``, ``train``, ``slass_lab.benchmarks`` (siblings: none imports another)
6     ``slass_lab.cli`` (the ``slass`` command) and the ``slass_lab`` package itself
====  =======================================================================
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("slass_env", "policies", "train", "slass_lab")

#: floor -> the module groups on it; a module belongs to the group with the longest matching prefix
FLOORS: list[list[str]] = [
    ["slass_env.model", "slass_env.argtypes", "slass_env.parallel", "slass_env._version"],
    ["slass_env.belief"],
    ["slass_env.task"],
    ["slass_env.envs", "slass_env"],
    ["policies", "slass_env.integrations"],
    ["slass_lab.experiments", "train", "slass_lab.benchmarks"],
    ["slass_lab.cli", "slass_lab"],
]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path, root: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in the file (function bodies included;
    ``if TYPE_CHECKING:`` blocks excluded)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    tree = ast.parse(path.read_text(), str(path))
    type_only = {  # imports under ``if TYPE_CHECKING:`` never run: annotations, not dependencies
        id(n)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and getattr(block.test, "id", getattr(block.test, "attr", "")) == "TYPE_CHECKING"
        for stmt in block.body
        for n in ast.walk(stmt)
    }
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            out.add(prefix)
            out.update(f"{prefix}.{a.name}" for a in node.names)  # "from pkg import module"
    return out


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    files = [p for pkg in packages if (root / pkg).is_dir() for p in (root / pkg).rglob("*.py")]
    modules = {module_name(p, root): p for p in files}
    graph = {}
    for mod, path in modules.items():
        graph[mod] = {m for m in imports_of(path, root) if m in modules and m != mod}
    return graph


def group_of(module: str, floors=FLOORS) -> tuple[int, str] | None:
    best = None
    for level, groups in enumerate(floors):
        for g in groups:
            if (module == g or module.startswith(g + ".")) and (best is None or len(g) > len(best[1])):
                best = (level, g)
    return best


def violations(graph: dict[str, set[str]], floors=FLOORS) -> list[str]:
    out = []
    for mod, deps in sorted(graph.items()):
        mine = group_of(mod, floors)
        if mine is None:
            out.append(f"{mod} is on no floor")
            continue
        for dep in sorted(deps):
            theirs = group_of(dep, floors)
            if theirs is None:
                continue
            if theirs[0] > mine[0]:
                out.append(f"{mod} (floor {mine[0]}) imports {dep} (floor {theirs[0]}): up a floor")
            elif theirs[0] == mine[0] and theirs[1] != mine[1] and mine[1] != "slass_env":
                out.append(f"{mod} imports its sibling {dep} on floor {mine[0]}")
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_runs_up_a_floor_or_across_siblings():
    assert violations(import_graph(ROOT)) == []


def test_no_import_cycles():
    graph = import_graph(ROOT)
    # a package importing its own submodules is a container, not a cycle
    pruned = {m: {d for d in deps if not d.startswith(m + ".")} for m, deps in graph.items()}
    assert cycles(pruned) == []


def test_the_controllers_rooms_stay_apart():
    """``policies.mi`` (the paper's controller) and ``policies.learned`` (trained agents) share
    only the rooms of ``policies`` itself (the interface, the projection, the approach slots)."""
    graph = import_graph(ROOT)
    crossing = [
        (m, d)
        for m, deps in graph.items()
        for d in deps
        for a, b in (("policies.mi", "policies.learned"), ("policies.learned", "policies.mi"))
        if (m == a or m.startswith(a + ".")) and (d == b or d.startswith(b + "."))
    ]
    assert crossing == []


def test_every_module_is_on_a_floor():
    assert [m for m in import_graph(ROOT) if group_of(m) is None] == []


def test_tests_and_benchmarks_never_reach_into_the_test_folder():
    graph = import_graph(ROOT)
    assert not [m for m, deps in graph.items() if any(d.startswith("tests") for d in deps)]


# ------------------------------------------------------------------ the checker itself
def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path


@pytest.mark.parametrize(
    "files, expected",
    [
        # the fault of the old main: the bottom floor's CLI imported policies in a function
        (
            {
                "slass_env/__init__.py": "",
                "slass_env/model/__init__.py": "",
                "slass_env/model/cli.py": "def f():\n    from policies.registry import make\n",
                "policies/__init__.py": "",
                "policies/registry.py": "",
            },
            "up a floor",
        ),
        (
            {
                "slass_lab/experiments/__init__.py": "",
                "slass_lab/experiments/a.py": "import train.common\n",
                "train/__init__.py": "",
                "train/common.py": "",
            },
            "sibling",
        ),
        (
            {
                "slass_env/__init__.py": "",
                "slass_env/belief/__init__.py": "",
                "slass_env/belief/x.py": "from ..task import core\n",
                "slass_env/task/__init__.py": "",
                "slass_env/task/core.py": "",
            },
            "up a floor",
        ),
    ],
)
def test_checker_catches_a_violation(tmp_path, files, expected):
    graph = import_graph(_tree(tmp_path, files))
    found = violations(graph)
    assert found and any(expected in v for v in found), found


def test_checker_catches_a_cycle(tmp_path):
    root = _tree(
        tmp_path,
        {
            "policies/__init__.py": "",
            "policies/a.py": "from . import b\n",
            "policies/b.py": "def f():\n    from .a import x\n",
        },
    )
    assert cycles(import_graph(root)) == [["policies.a", "policies.b"]]


def test_checker_ignores_type_only_imports(tmp_path):
    root = _tree(
        tmp_path,
        {
            "slass_env/__init__.py": "",
            "slass_env/model/__init__.py": "",
            "slass_env/model/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from policies import x\n",
            "policies/__init__.py": "",
        },
    )
    assert violations(import_graph(root)) == []
