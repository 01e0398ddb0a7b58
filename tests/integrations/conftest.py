"""The integration tests run in a venv with their library installed (``make test-integrations``
makes one venv per extra: TorchRL and BenchMARL conflict); elsewhere their files are not
collected (a missing library is not a failure of the package)."""

from __future__ import annotations

import importlib

#: test file -> the module it needs (imported to tell: ray without RLlib's extras is there but unusable)
NEEDS = {
    "test_torchrl.py": "torchrl",
    "test_benchmarl.py": "slass_env.integrations.benchmarl",
    "test_rllib.py": "slass_env.integrations.rllib",
    "test_cleanrl_ppo.py": "torch",
}


def _installed(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


collect_ignore = [name for name, module in NEEDS.items() if not _installed(module)]
