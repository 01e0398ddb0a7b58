"""Every public function and method of the package has type hints on its parameters and
its return (``py.typed`` ships with each package)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("slass_env", "policies", "train", "slass_lab")


def _public_defs(tree: ast.Module):
    """(qualified name, def) for module-level functions and methods of public classes."""
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
            yield node.name, node
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) and (
                    not item.name.startswith("_") or item.name == "__init__"
                ):
                    yield f"{node.name}.{item.name}", item


def missing_hints(path: Path) -> list[str]:
    out = []
    for name, fn in _public_defs(ast.parse(path.read_text())):
        args = fn.args.posonlyargs + fn.args.args + fn.args.kwonlyargs
        args = [a for a in args if a.arg not in ("self", "cls")]
        args += [a for a in (fn.args.vararg, fn.args.kwarg) if a is not None]
        untyped = [a.arg for a in args if a.annotation is None]
        if untyped:
            out.append(f"{path.relative_to(ROOT)}:{fn.lineno} {name}: parameter(s) {untyped}")
        if fn.returns is None and fn.name != "__init__":
            is_property = any(
                getattr(d, "id", getattr(d, "attr", "")) in ("property", "cached_property") for d in fn.decorator_list
            )
            out.append(f"{path.relative_to(ROOT)}:{fn.lineno} {name}: return" + (" (property)" if is_property else ""))
    return out


def test_every_public_function_has_type_hints():
    found = [m for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py")) for m in missing_hints(p)]
    assert found == [], "\n".join(found)


def test_every_package_ships_py_typed():
    assert all((ROOT / pkg / "py.typed").is_file() for pkg in PACKAGES)
