"""Fixtures and constants shared by the test files."""

from __future__ import annotations

import warnings

import pytest

#: The headless human-mode warning (no display here): expected, once per process.
NO_DISPLAY = r"render_mode='human': matplotlib backend .* cannot open a window"


@pytest.fixture
def no_warnings():
    """Every warning is an error, except the expected headless human-mode one and the one
    for PettingZoo's API tests' own dummy reset option ``{"options": 1}``."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=NO_DISPLAY)
        warnings.filterwarnings("ignore", message=r"ignoring unknown reset option\(s\) \['options'\]")
        yield
