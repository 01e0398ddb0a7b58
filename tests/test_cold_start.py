"""numba's cache in fresh processes: ``slass warmup`` compiles what a first episode and a
first decision use, and a read-only installation still caches (in numba's per-user folder)
and loads its kernels from there the next time. Fresh processes compile, so these are slow
tests; none of them times anything (slass_lab/benchmarks/bench_cold_start.py prints the figures)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import slass_env

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]

#: A first episode step (and, with "decide", a first MI decision); prints the numba
#: dispatchers of the project's modules that compiled (missed the cache) and how many loaded.
_EPISODE = """
import json, sys
import gymnasium as gym
import numpy as np
import slass_env
from numba.extending import is_jitted
env = gym.make("SLASS-v0", num_robots=2)
obs, _ = env.reset(seed=0)
env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
if "decide" in sys.argv:
    import policies
    from policies import Decision
    policies.make("mi").act(Decision.from_env(env, obs))
misses, hits = [], 0
for name, module in list(sys.modules.items()):
    if name.split(".")[0] in ("slass_env", "policies"):
        for obj in vars(module).values():
            if is_jitted(obj):
                hits += sum(obj.stats.cache_hits.values())
                if sum(obj.stats.cache_misses.values()):
                    misses.append(name + "." + obj.py_func.__name__)
print(json.dumps({"file": slass_env.__file__, "hits": hits, "misses": sorted(set(misses))}))
"""


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_") and k != "XDG_CACHE_HOME"}
    return {**env, **extra}


def _episode(env: dict[str, str], *args: str, prefix: list[str] | None = None, cwd: Path = REPO) -> dict:
    cmd = [*(prefix or []), sys.executable, "-c", _EPISODE, *args]
    out = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.splitlines()[-1])


def test_warmup_compiles_what_a_first_step_and_decision_use(tmp_path):
    """After ``slass warmup`` into an empty cache, a fresh process's first step and first MI
    decision compile nothing: every kernel they call loads from the cache."""
    cache = tmp_path / "numba"
    env = _clean_env(NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run(
        [sys.executable, "-m", "slass_lab.cli", "warmup"],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"numba cache: {cache} (NUMBA_CACHE_DIR)" in out.stdout and "MI decision" in out.stdout
    assert list(cache.rglob("*.nbi")), "warmup wrote no cache index"
    got = _episode(env, "decide")
    assert got["misses"] == [] and got["hits"] > 0


def _read_only(site: Path) -> list[str]:
    """A command prefix that runs the command with ``site`` read-only (root ignores the
    permission bits: a read-only bind mount in a mount namespace of its own), or skip."""
    if os.geteuid() != 0:
        for path in [site, *site.rglob("*")]:
            if path.is_dir():
                path.chmod(0o555)
        return []
    if shutil.which("unshare") is None:
        pytest.skip("running as root without unshare: no way to make a folder read-only for root")
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("running as root, and unshare -m (a private mount namespace) is not allowed here")
    script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" && exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, str(site)]


def test_read_only_installation_caches_in_the_user_folder(tmp_path):
    """The package installed where no one may write (a read-only site-packages): a first
    process still runs, its kernels go to numba's per-user cache (``~/.cache/numba``), and
    the next process loads them from there."""
    site, home = tmp_path / "site", tmp_path / "home"
    shutil.copytree(
        Path(slass_env.__file__).parent, site / "slass_env", ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]")
    )
    home.mkdir()
    prefix = _read_only(site)
    env = _clean_env(HOME=str(home), PYTHONPATH=str(site), PYTHONDONTWRITEBYTECODE="1")
    first = _episode(env, prefix=prefix, cwd=tmp_path)
    assert first["file"] == str(site / "slass_env" / "__init__.py")  # the read-only copy ran
    assert first["misses"]  # an empty cache: it compiled
    assert not list(site.rglob("__pycache__")) and not list(site.rglob("*.nbi"))  # nothing written beside it
    user_cache = home / ".cache" / "numba"
    assert list(user_cache.rglob("*.nbi")), "no cache in numba's per-user folder"
    second = _episode(env, prefix=prefix, cwd=tmp_path)
    assert second["misses"] == [] and second["hits"] > 0  # loaded from the per-user cache
