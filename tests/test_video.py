"""Gymnasium's RecordVideo on SLASS-v0 (the optional ``video`` extra: ``pip install slass[video]``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from helpers import SMALL

import slass_env  # noqa: F401  (registers SLASS-v0)

pytest.importorskip("moviepy", reason="the video extra is not installed")


def test_record_video_writes_one_mp4_per_episode(tmp_path):
    env = gym.make("SLASS-v0", render_mode="rgb_array", num_robots=2, max_cycles=12, **SMALL)
    env = gym.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    for seed in (0, 1):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(np.ones(4, np.float32))
            done = term or trunc
    env.close()
    videos = sorted(p.name for p in tmp_path.glob("*.mp4"))
    assert videos == ["rl-video-episode-0.mp4", "rl-video-episode-1.mp4"]
    assert all((tmp_path / v).stat().st_size > 1000 for v in videos)
