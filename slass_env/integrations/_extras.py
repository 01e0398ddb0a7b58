"""A missing optional dependency, named with the extra that installs it."""

from __future__ import annotations

import importlib
from types import ModuleType


def require(module: str, extra: str, what: str) -> ModuleType:
    """``import module``, or an ``ImportError`` that says ``pip install "slass[extra]"``."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        hint = f'pip install "slass[{extra}]"'
        raise ImportError(f"{what} needs {module}, which does not import here: {hint} ({e})") from e
