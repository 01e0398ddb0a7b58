"""MAPPO and IPPO from BenchMARL on SLASS, with the task the project ships
(``pip install "slass[benchmarl]"``; BenchMARL 1.5 needs TorchRL < 0.12, so give it a venv of
its own, apart from ``slass[torchrl]``).

    python examples/benchmarl_mappo_ippo.py                      # 6,000 frames each, K = 2
    python examples/benchmarl_mappo_ippo.py --algorithms mappo,ippo,masac --frames 100000 --robots 3
"""

import argparse
import tempfile

import torch
from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

from slass_env.integrations.benchmarl import SLASSTask

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}
ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--algorithms", default="mappo,ippo", help=f"comma-separated, of {sorted(ALGORITHMS)}")
ap.add_argument("--frames", type=int, default=6000, help="environment frames (steps of the team) per algorithm")
ap.add_argument("--robots", type=int, default=2, choices=range(1, 7), help="team size K")
ap.add_argument("--max-cycles", type=int, default=200, help="episode length limit")
ap.add_argument("--seed", type=int, default=0)
args = ap.parse_args()
unknown = sorted(set(args.algorithms.split(",")) - set(ALGORITHMS))
if unknown:
    ap.error(f"--algorithms: unknown {unknown}; choose from {sorted(ALGORITHMS)}")
torch.set_num_threads(1)  # faster on small CPUs

task = getattr(SLASSTask, f"K{args.robots}")
task = task.get_task(config={**task.default_config(), "max_cycles": args.max_cycles})

config = ExperimentConfig.get_from_yaml()  # BenchMARL's defaults, then a small CPU run
config.max_n_frames = args.frames
config.on_policy_collected_frames_per_batch = min(args.frames, 2000)
config.on_policy_n_envs_per_worker = 16  # episodes advanced as one batch
config.off_policy_collected_frames_per_batch = min(args.frames, 1000)
config.off_policy_n_envs_per_worker = 16
config.off_policy_init_random_frames = 0
config.evaluation = False
config.loggers = []  # ["csv"] or ["wandb"] to keep the curves
config.save_folder = tempfile.mkdtemp(prefix="slass-benchmarl-")
config.checkpoint_at_end = False

for name in args.algorithms.split(","):
    experiment = Experiment(
        task=task,
        algorithm_config=ALGORITHMS[name].get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=config,
    )
    experiment.run()
    print(f"{name}: {experiment.total_frames} frames, mean return {experiment.mean_return:.2f}")
