"""The CleanRL-style PPO example runs as written on the batched vector env and reads today's
Gymnasium episode statistics (``info["episode"]`` with ``info["_episode"]``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_cleanrl_style_ppo_reads_the_episode_statistics():
    cmd = [sys.executable, str(ROOT / "examples" / "cleanrl_ppo.py"), "--total-timesteps", "2048",
           "--num-envs", "8", "--num-steps", "128", "--max-cycles", "20"]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [line.split() for line in out.stdout.splitlines() if line.startswith("iteration")]
    assert len(rows) == 2, out.stdout
    for row in rows:
        fields = dict(zip(row[::2], row[1::2]))
        assert int(fields["episodes"]) == 8 * 6  # 8 envs, each ends 6 episodes of 20 steps in 128
        assert fields["return"] != "-" and fields["success"] != "-"  # both read from the infos
