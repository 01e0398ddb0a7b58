"""A policy in a user's own loop: it refuses a belief it does not read, and an unseeded
first ``act`` still gives the same episode for the same seed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from helpers import SMALL, archived

import policies
import slass_env  # noqa: F401
from policies import Decision


def _loop(policy_name: str, steps: int = 12, **kw) -> list[np.ndarray]:
    env = gym.make("SLASS-v0", max_cycles=steps, **{**SMALL, **kw})
    policy = policies.make(policy_name)
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(steps):
        a = policy.act(Decision.from_env(env, obs)).reshape(-1)
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return actions


def test_a_scripted_policy_refuses_a_belief_it_does_not_read():
    with pytest.raises(ValueError, match="belief"):
        _loop("two-stage")  # reads the two-stage belief; the env has the RBPF
    with pytest.raises(ValueError, match="belief"):
        _loop("mi", belief="two_stage")
    assert len(_loop("two-stage", steps=3, belief="two_stage")) == 3


@pytest.mark.parametrize("name", ["random", "flocking"])
def test_an_unseeded_first_act_gives_the_same_episode_for_the_same_seed(name):
    a, b = _loop(name), _loop(name)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_a_learned_agent_reads_any_belief():
    policy = policies.make("sb3", model=archived("sac_K2"))
    policy.check(slass_env.SLASSConfig(num_robots=2, belief="two_stage"))  # no error
    with pytest.raises(ValueError, match="model"):
        policies.make("sb3", model=3)
