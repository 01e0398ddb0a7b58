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


def _mypy_config() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]


def test_mypy_checks_these_packages_and_ignores_only_third_party_imports():
    """``make typecheck`` (part of ``make test``) runs mypy on the same packages; only
    third-party modules without types are let off, by name, and no module's errors are."""
    config = _mypy_config()
    assert sorted(config["files"]) == sorted(PACKAGES)
    assert config["check_untyped_defs"] is True and not config.get("ignore_errors", False)
    assert not config.get("ignore_missing_imports", False)  # per module only
    for override in config.get("overrides", []):
        assert set(override) == {"module", "ignore_missing_imports"}, override
        for module in override["module"]:
            assert module.split(".")[0] not in PACKAGES, module
    makefile = (ROOT / "Makefile").read_text()
    assert "test: lint typecheck" in makefile
    assert "typecheck: $(STAMP)\n\t$(BIN)/mypy\n" in makefile


def test_every_type_ignore_names_its_code_and_why():
    """A ``# type: ignore[code]`` says why, after it or in a comment line above it."""
    found = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            lines = path.read_text().splitlines()
            for n, line in enumerate(lines):
                if "# type: ignore" not in line:
                    continue
                rest = line.split("# type: ignore", 1)[1]
                said = "#" in rest or (n > 0 and lines[n - 1].strip().startswith("#"))
                if not rest.startswith("[") or not said:
                    found.append(f"{path.relative_to(ROOT)}:{n + 1}")
    assert found == [], found
