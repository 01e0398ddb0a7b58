"""RLlib (new API stack) takes SLASS in the forms slass_env.integrations.rllib documents."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from slass_env.integrations import rllib as slass_rllib

ROOT = Path(__file__).resolve().parents[2]


def test_the_multi_agent_env_runs_over_episode_ends_with_fixed_infos():
    env = slass_rllib.make_multi_agent_env({"num_robots": 2, "num_robot_particles": 12, "num_source_particles": 10,
                                            "max_cycles": 4})  # fmt: skip
    obs, infos = env.reset(seed=0)
    assert set(obs) == {"robot_0", "robot_1"}
    keys = {a: set(i) for a, i in infos.items()}
    for _ in range(2):
        for _t in range(4):
            obs, rew, term, trunc, infos = env.step({a: np.array([1.0, 0.0], np.float32) for a in obs})
            assert {a: set(i) for a, i in infos.items()} == keys
        assert trunc["__all__"] and not term["__all__"]
        obs, infos = env.reset()


def test_the_documented_example_trains_both_with_a_remote_env_runner():
    """The example as a user runs it: single-agent PPO on "slass_env:SLASS-v0", then one shared
    policy over the PettingZoo env, each with one remote env runner (a separate process)."""
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "rllib_ppo.py"), "--iterations", "1"],
        capture_output=True, text=True, timeout=900, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [line for line in out.stdout.splitlines() if "agent 0 return" in line]
    assert [line.split()[0] for line in lines] == ["single-agent", "multi-agent"], out.stdout
    assert all(np.isfinite(float(line.split()[-1])) for line in lines)
