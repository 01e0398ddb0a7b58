"""BenchMARL trains on the task the project ships, with no task class of the user's."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from slass_env.integrations.benchmarl import SLASSTask, SLASSTaskClass

ROOT = Path(__file__).resolve().parents[2]


def test_the_task_builds_the_pettingzoo_env_with_its_specs():
    task = SLASSTask.K3.get_task(config={**SLASSTask.K3.default_config(), "max_cycles": 5})
    assert isinstance(task, SLASSTaskClass) and task.max_steps(None) == 5
    env = task.get_env_fun(num_envs=4, continuous_actions=True, seed=0, device="cpu")()
    assert env.batch_size == (4,)  # BenchMARL's envs per worker as one batched env
    assert task.group_map(env) == {"robot": ["robot_0", "robot_1", "robot_2"]}
    assert task.observation_spec(env)["robot", "observation"].shape[0] == 3  # unbatched, as BenchMARL wants
    assert task.state_spec(env)["state"].shape == env.observation_spec["state"].shape[1:]
    assert task.action_mask_spec(env) is None and task.supports_continuous_actions()
    td = env.rollout(12, break_when_any_done=False)
    assert int(td["next", "done"].sum()) == 2 * 4
    logged = SLASSTaskClass.log_info(td)
    assert logged["collection/slass/success"] == 0.0 and logged["collection/slass/source_error"] > 0


def test_a_partial_config_keeps_the_tasks_team_and_sources():
    task = SLASSTask.K3.get_task(config={"max_cycles": 50})
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    assert env.config.num_robots == 3 and env.config.source_position == "random" and env.config.max_cycles == 50
    with pytest.raises(ValueError, match="num_robots: task K1 has 1 robots"):
        SLASSTask.K1.get_task(config={"num_robots": 4})


def test_bad_task_configs_are_refused_naming_the_field():
    with pytest.raises(TypeError, match="unexpected keyword argument 'robots'"):
        SLASSTask.K2.get_task(config={"robots": 2})
    with pytest.raises(ValueError, match="max_cycles"):
        SLASSTask.K2.get_task(config={"max_cycles": 0})
    with pytest.raises(ValueError, match="continuous"):
        SLASSTask.K2.get_task().get_env_fun(1, False, 0, "cpu")


def test_the_documented_example_trains_mappo_and_ippo():
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "benchmarl_mappo_ippo.py"), "--frames", "1600", "--max-cycles", "50"],
        capture_output=True, text=True, timeout=900, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [line for line in out.stdout.splitlines() if "frames, mean return" in line]
    assert [line.split(":")[0] for line in lines] == ["mappo", "ippo"], out.stdout
    assert all(line.split()[1] == "1600" for line in lines)  # 16 envs x 100 steps
    assert torch.isfinite(torch.tensor([float(line.split()[-1]) for line in lines])).all()
