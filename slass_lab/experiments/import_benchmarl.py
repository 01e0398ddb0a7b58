"""BenchMARL actors (``slass_lab.experiments.benchmarl_campaign``) as SLASS agent files.

    python -m slass_lab.experiments.import_benchmarl runs/benchmarl

For every run folder with an ``actor.pt`` and ``actor.json``, writes ``agent.pt`` + ``agent.json``
in the project's safe format (:mod:`policies.learned.format`), route ``shared``: one network for
every robot, on the PettingZoo env's per-robot observation. BenchMARL's continuous actor is an
MLP whose output halves are the loc and scale of a ``TanhNormal``; its deterministic action is
``tanh(loc)``, which is exactly Stable-Baselines3's SAC actor (``latent_pi``, then ``mu``, then
tanh), so the actor becomes an SB3 ``SACPolicy`` with the same layers (its critic is not used to
act, and is left at SB3's initialisation). The import checks that both give the same actions
on the observations of a short episode. Then ``slass compare --policies sb3:RUN/agent.pt``
evaluates it like any learned agent.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def import_run(run_dir: Path) -> Path:
    """``run_dir/agent.pt`` from ``run_dir/actor.pt`` (returns its path)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    from policies.learned.format import save_agent
    from slass_env.envs.pz_env import SLASSParallelEnv

    meta = json.loads((run_dir / "actor.json").read_text())
    layers = torch.load(run_dir / "actor.pt", weights_only=True)
    k = int(meta["num_robots"])
    pz = SLASSParallelEnv(num_robots=k)
    obs_space, act_space = pz.observation_space("robot_0"), pz.action_space("robot_0")
    indices = sorted({int(name.split(".")[0]) for name in layers})
    hidden = [int(layers[f"{i}.weight"].shape[0]) for i in indices[:-1]]

    class _Spaces(gym.Env):  # SB3 builds its policy from an env's spaces; nothing steps it
        observation_space, action_space = obs_space, act_space

    torch.manual_seed(0)  # the unused critic's initialisation: the same file for the same actor
    model = SAC(
        "MlpPolicy", _Spaces(), policy_kwargs={"net_arch": hidden, "activation_fn": torch.nn.Tanh}, device="cpu"
    )
    actor = model.policy.actor
    linears: list[Any] = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
    act_dim = act_space.shape[0]
    with torch.no_grad():
        for lin, i in zip(linears, indices):
            w, b = layers[f"{i}.weight"], layers[f"{i}.bias"]
            if lin is actor.mu:
                w, b = w[:act_dim], b[:act_dim]  # the loc half; the scale half is exploration only
            lin.weight.copy_(w)
            lin.bias.copy_(b)
    _check_same_actions(model, layers, indices, pz, act_dim)
    out = run_dir / "agent.pt"
    group = f"{meta['algorithm'].lower()}_K{k}"
    save_agent(model, out, {"name": f"{group}_s{meta['seed']}", "benchmarl": meta, "num_robots": k}, route="shared")
    return out


def _check_same_actions(model, layers, indices, pz, act_dim: int) -> None:
    import torch

    obs, _ = pz.reset(seed=0)
    rows = []
    for _ in range(20):
        rows += list(obs.values())
        obs, *_ = pz.step({a: np.array([1.0, 1.0], np.float32) for a in pz.agents})
    x = torch.as_tensor(np.stack(rows))
    h = x
    for j, i in enumerate(indices):
        h = h @ layers[f"{i}.weight"].T + layers[f"{i}.bias"]
        h = torch.tanh(h) if j < len(indices) - 1 else torch.tanh(h[..., :act_dim])
    sb3, _ = model.predict(x.numpy(), deterministic=True)
    gap = float(np.abs(sb3 - h.numpy()).max())
    if gap > 1e-5:
        raise RuntimeError(f"the imported agent's actions differ from the BenchMARL actor's by {gap}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="the campaign's --out folder")
    args = ap.parse_args(argv)
    if not args.runs.is_dir():
        ap.error(f"{args.runs} is not a folder")
    done = [p.parent for p in sorted(args.runs.glob("*/actor.pt"))]
    if not done:
        ap.error(f"no finished run (RUN/actor.pt) in {args.runs}")
    for run_dir in done:
        print(import_run(run_dir), file=sys.stdout)


if __name__ == "__main__":
    main()
