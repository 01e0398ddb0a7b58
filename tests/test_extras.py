"""A missing optional dependency is named with the extra that installs it."""

from __future__ import annotations

import sys

import pytest

import policies


@pytest.mark.parametrize("missing", ["stable_baselines3", "torch"])
@pytest.mark.parametrize("name,kw", [("learned", {"num_robots": 2}), ("sb3", {"model": "x"})])
def test_a_learned_agent_without_its_libraries_names_the_rl_extra(monkeypatch, missing, name, kw):
    monkeypatch.setitem(sys.modules, missing, None)  # as if not installed: its import raises ImportError
    with pytest.raises(ImportError, match=r'pip install "slass\[rl\]"'):
        policies.make(name, **kw)


@pytest.mark.parametrize("module,extra", [("benchmarl", "benchmarl"), ("rllib", "rllib")])
def test_an_integration_without_its_library_names_its_extra(monkeypatch, module, extra):
    monkeypatch.setitem(sys.modules, {"benchmarl": "benchmarl", "rllib": "ray.rllib"}[module], None)
    monkeypatch.delitem(sys.modules, f"slass_env.integrations.{module}", raising=False)
    with pytest.raises(ImportError, match=rf'pip install "slass\[{extra}\]"'):
        __import__(f"slass_env.integrations.{module}")
