"""MAPPO and IPPO (and MASAC) trained with BenchMARL on SLASS, exported as SLASS agents.

Runs in the BenchMARL venv (``make .venv-benchmarl/.installed-stamp``)::

    .venv-benchmarl/bin/python -m slass_lab.experiments.benchmarl_campaign --out runs/benchmarl \\
        --robots 2,3 --algorithms mappo,ippo --seeds 0,1,2 --frames 150000

Each run (``OUT/<algorithm>_K<k>_s<seed>/``) trains on the shipped task
(:class:`slass_env.integrations.benchmarl.SLASSTask`: random sources, the training filter,
500 cycles) with BenchMARL's default hyperparameters, then writes its actor as ``actor.pt``
(the MLP's tensors, a plain state dict) and ``actor.json`` (sizes, activation, frames, wall
time, versions). A finished run (its ``actor.pt`` there) is skipped, so the command resumes a
killed campaign; a killed run restarts from its latest BenchMARL checkpoint.

``python -m slass_lab.experiments.import_benchmarl OUT`` (in the main venv) then turns every actor into a
SLASS agent file that ``slass compare --policies sb3:OUT/<run>/agent.pt`` evaluates on the
same trials as MI (``docs/benchmarl.md``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ALGORITHMS = ("mappo", "ippo", "masac")


def parse_list(kind: Callable[[str], Any], text: str) -> list:
    out = [kind(x) for x in text.split(",") if x.strip()]
    if len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"repeated values in {text!r}")
    return out


def latest_checkpoint(run_dir: Path) -> Path | None:
    found = sorted(run_dir.glob("**/checkpoints/checkpoint_*.pt"), key=lambda p: int(p.stem.split("_")[-1]))
    return found[-1] if found else None


def export_actor(experiment: Any, run_dir: Path, meta: dict) -> None:
    """The actor's MLP as plain tensors, checked against BenchMARL's own deterministic action."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    params = {k: v for k, v in experiment.policy.state_dict().items() if ".mlp.params." in k and torch.is_tensor(v)}
    layers = {k.split(".mlp.params.")[1]: v.detach().clone() for k, v in params.items()}
    indices = sorted({int(k.split(".")[0]) for k in layers})
    sizes = [tuple(layers[f"{i}.weight"].shape) for i in indices]

    def forward(obs):
        h = obs
        for j, i in enumerate(indices):
            h = h @ layers[f"{i}.weight"].T + layers[f"{i}.bias"]
            if j < len(indices) - 1:
                h = torch.tanh(h)
        return torch.tanh(h[..., : h.shape[-1] // 2])  # TanhNormal's deterministic action: tanh(loc)

    env = experiment.test_env
    td = env.rollout(20, policy=experiment.policy, break_when_any_done=False)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = experiment.policy(td.exclude(("robot", "action")))
    ours = forward(td["robot", "observation"])
    gap = float((ours - td["robot", "action"]).abs().max())
    if gap > 1e-5:
        raise RuntimeError(f"the exported actor differs from BenchMARL's deterministic action by {gap}")
    torch.save(layers, run_dir / "actor.pt.tmp")
    (run_dir / "actor.pt.tmp").replace(run_dir / "actor.pt")
    (run_dir / "actor.json").write_text(
        json.dumps({**meta, "layers": [list(s) for s in sizes], "activation": "tanh", "max_abs_gap": gap}, indent=2)
    )


def run(args: argparse.Namespace, algorithm: str, k: int, seed: int) -> None:
    import benchmarl
    import torch
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from slass_env.integrations.benchmarl import SLASSTask

    run_dir = args.out / f"{algorithm}_K{k}_s{seed}"
    if (run_dir / "actor.pt").exists():
        print(f"{run_dir.name}: done, skipped", flush=True)
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    task = getattr(SLASSTask, f"K{k}").get_task()
    config = ExperimentConfig.get_from_yaml()  # BenchMARL's defaults, but for:
    config.max_n_frames = args.frames
    config.on_policy_n_envs_per_worker = config.off_policy_n_envs_per_worker = 10  # one batched env of 10
    config.evaluation = False  # evaluated afterwards on the comparison's trials
    config.loggers = ["csv"]
    config.save_folder = str(run_dir)
    config.checkpoint_interval = config.on_policy_collected_frames_per_batch * 5
    config.keep_checkpoints_num = 1
    config.checkpoint_at_end = True
    ckpt = latest_checkpoint(run_dir)
    if ckpt is not None:
        config.restore_file = str(ckpt)
    algo = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[algorithm].get_from_yaml()
    t0 = time.time()
    experiment = Experiment(task=task, algorithm_config=algo, model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=seed, config=config)  # fmt: skip
    experiment.run()
    meta = {
        "algorithm": algorithm.upper(), "num_robots": k, "seed": seed, "frames": int(experiment.total_frames),
        "wall_time_s": round(time.time() - t0, 1), "resumed_from": str(ckpt) if ckpt else None,
        "task_config": task.config, "command": " ".join(sys.argv), "final_mean_return": float(experiment.mean_return),
        "libraries": {"benchmarl": benchmarl.__version__ if hasattr(benchmarl, "__version__") else "?",
                      "torch": torch.__version__, "python": platform.python_version()},
    }  # fmt: skip
    export_actor(experiment, run_dir, meta)
    print(f"{run_dir.name}: {meta['frames']} frames in {meta['wall_time_s']} s", flush=True)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/benchmarl"))
    ap.add_argument("--robots", type=lambda s: parse_list(int, s), default=[2, 3])
    ap.add_argument("--algorithms", type=lambda s: parse_list(str, s), default=["mappo", "ippo"])
    ap.add_argument("--seeds", type=lambda s: parse_list(int, s), default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=150_000, help="env frames (team steps) per run")
    args = ap.parse_args(argv)
    bad = sorted(set(args.algorithms) - set(ALGORITHMS))
    if bad:
        ap.error(f"--algorithms: unknown {bad}; choose from {list(ALGORITHMS)}")
    if any(not 1 <= k <= 6 for k in args.robots):
        ap.error("--robots: team sizes 1 to 6")
    if any(s < 0 for s in args.seeds) or args.frames < 1:
        ap.error("--seeds must be >= 0 and --frames >= 1")
    for k in args.robots:
        for algorithm in args.algorithms:
            for seed in args.seeds:
                run(args, algorithm, k, seed)


if __name__ == "__main__":
    main()
