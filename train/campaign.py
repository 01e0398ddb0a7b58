"""The training campaign behind the shipped agents: resumable, here or on Ray.

Every (algorithm, K, seed) run of the plan:

    python -m train.campaign --out runs/v2                         # every run of the plan, in order
    python -m train.campaign --out runs/v2 --workers 2             # two runs at once (local pool)
    python -m train.campaign --out runs/v2 --backend ray --address HEAD:6379   # on a Ray cluster
    python -m train.campaign --out runs/v2 --dry-run               # print the commands only
    python -m train.campaign --out runs/v2 --only ppo_K2,sac_K1_s0

A run whose ``metadata.json`` exists is finished and skipped; every other is a job
(:mod:`train.sweep`) that runs ``slass train ... --resume`` in a process of its own, so it
continues from its latest checkpoint (:mod:`train.resume`): after a kill of the campaign the
same command continues each run, and a run whose worker dies (SIGKILL, a lost Ray node) is
run again on another worker (up to :data:`slass_env.parallel.MAX_ATTEMPTS` times), losing
only the steps since its checkpoint. ``--backend local`` is a pool of ``--workers``
processes (1: the runs in order); ``--backend ray`` makes each run a Ray task of one CPU,
on a local Ray or the cluster at ``--address`` (whose nodes must all see ``--out`` at the
same path: a shared file system). A line per finished run, a summary table at the end;
exit 1 when a run failed.

No run is trained twice at once: a trainer holds its run's lock (``<run>/.train.lock``,
:func:`train.record.lock_run`), so a second campaign on the same ``--out`` waits
``--lock-wait`` seconds for a run the first is training, then reports it failed (the first
run is untouched). A pool worker exits within half a second of its campaign's death, its
run with it (kill -9 included): no trainer outlives its campaign.

The plan (:data:`PLAN`): centralised PPO and SAC for K = 1, 2, 3 and a shared-parameter PPO
over agents with the ``"neighbours"`` per-robot observation (one network for any K), trained
at K = 3 and on K = 1..5 at once (``--team-sizes``), DAgger's imitation of MI for
K = 1, 2 (:class:`DaggerRun`) and for one per-robot network on K = 1..5
(:class:`DaggerSharedRun`), each with training seeds 0, 1, 2;
random sources over the whole area in 75 % of the episodes (the paper's in 25 %), the
separation penalty in the reward (:data:`SEPARATION` per pair closer than d_min per
cycle), cheaper training filters (the observation means the same) and evaluation on fixed
seeds never used for training (:mod:`train.evaluation`).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from slass_env.argtypes import finite_float, int_at_least
from slass_env.parallel import BACKENDS
from train.sweep import LOCK_WAIT_S, RunJob, run_jobs, summary_table

#: Flags shared by every run of the plan.
COMMON = [
    "--eval-freq", "250000",
    "--n-eval-episodes", "10",
    "--n-eval-random-source", "20",
    "--checkpoint-freq", "100000",
    "--no-progress",
]  # fmt: skip

#: Training filter per K (robot x source particles) and the evaluation filter during training.
PARTICLES = {1: (30, 30, None), 2: (50, 50, None), 3: (60, 60, 100)}


@dataclass(frozen=True)
class Run:
    algo: str  # slass train ALGO
    k: int
    seed: int
    steps: int
    extra: tuple[str, ...] = ()
    tag: str = ""  # a variant of the algorithm ("mix": trained on several team sizes)

    @property
    def group(self) -> str:
        """``<algo>[_<tag>]_K<k>``: the runs that differ only by seed."""
        return f"{self.algo.replace('-', '_')}{'_' + self.tag if self.tag else ''}_K{self.k}"

    @property
    def name(self) -> str:
        return f"{self.group}_s{self.seed}"

    def argv(self, out: Path) -> list[str]:
        m_r, m_s, m_eval = PARTICLES[self.k]
        flags = ["--num-robots", str(self.k), "--num-robot-particles", str(m_r), "--num-source-particles", str(m_s)]
        if m_eval is not None:
            flags += ["--eval-num-robot-particles", str(m_eval), "--eval-num-source-particles", str(m_eval)]
        return [
            self.algo,
            *flags,
            "--reward-separation", str(SEPARATION.get(self.k, 1.0)),
            "--seed", str(self.seed),
            "--total-timesteps", str(self.steps),
            "--out", str(out),
            "--run-name", self.name,
            *COMMON,
            *self.extra,
        ]  # fmt: skip


@dataclass(frozen=True)
class DaggerRun(Run):
    """A ``slass train dagger`` run (imitation of MI): its own flags, no RL ones; K = 1 on the
    paper's filter, K >= 2 on the training filter of :data:`PARTICLES`."""

    @property
    def group(self) -> str:
        return f"dagger_central_K{self.k}"

    def argv(self, out: Path) -> list[str]:
        flags = ["--num-robots", str(self.k)]
        if self.k > 1:
            m_r, m_s, _ = PARTICLES[self.k]
            flags += ["--num-robot-particles", str(m_r), "--num-source-particles", str(m_s)]
        return ["dagger", *flags, "--seed", str(self.seed), "--out", str(out), "--run-name", self.name, "--no-progress"]


@dataclass(frozen=True)
class DaggerSharedRun(Run):
    """A ``slass train dagger-shared`` run: one per-robot network imitating MI on the team
    sizes 1, 1, 2, 3, 4, 5 in turn (K = 1 twice: the size the PPO mix missed), the training
    filter 60x60 for every K, evaluated at every size (20 + 20 episodes each); one collecting
    process, as every campaign run keeps to one core."""

    @property
    def group(self) -> str:
        return "dagger_shared_K1"

    def argv(self, out: Path) -> list[str]:
        return [
            "dagger-shared", *DAGGER_SHARED,
            "--seed", str(self.seed), "--out", str(out), "--run-name", self.name, "--no-progress",
        ]  # fmt: skip


#: The flags of the shared imitation runs (:class:`DaggerSharedRun`).
DAGGER_SHARED = [
    "--team-sizes", "1,1,2,3,4,5", "--num-robots", "1",
    "--num-robot-particles", "60", "--num-source-particles", "60",
    "--n-eval-episodes", "20", "--n-eval-random-source", "20",
    "--demo-episodes", "600", "--rounds", "2", "--round-episodes", "450", "--workers", "1",
]  # fmt: skip

SEEDS = (0, 1, 2)
#: K = 3 learns nothing with a penalty of 1 per close pair and cycle (0 % success after 750k
#: steps, seed 0: three robots cannot all stop inside the 5 m radius often without coming
#: closer than 4 m, and the agent learned to stay away); 0.2 there.
SEPARATION = {1: 1.0, 2: 1.0, 3: 0.2}
PLAN: list[Run] = (
    [Run("ppo", k, s, 1_500_000) for s in SEEDS for k in (1, 2, 3)]
    + [Run("ppo-shared", 3, s, 3_000_000, ("--agent-observation", "neighbours")) for s in SEEDS]
    + [Run("sac", k, s, 200_000) for s in SEEDS for k in (1, 2, 3)]
    # one network for K = 1..5 (the agent trained at K = 3 alone does not generalise to
    # other team sizes): every team size in every rollout; evaluations during training at K = 3
    + [
        Run("ppo-shared", 3, s, 3_000_000, ("--agent-observation", "neighbours", "--team-sizes", "1,2,3,4,5"), "mix")
        for s in SEEDS
    ]
    # K = 1 with the belief's source error in the reward (reward_estimate): the K = 1 agents
    # above fail by time-outs with the source estimate 10-90 m off (they head for it and
    # hover), where MI moves to localise the source first
    + [Run("ppo", 1, s, 1_500_000, ("--reward-estimate", "1.0"), "est") for s in SEEDS]
    # the same with twice the weight on the source error: the K = 1 "est" agents still time out
    # where the belief's source estimate drifts off while the robot is near the source
    + [Run("ppo", 1, s, 1_500_000, ("--reward-estimate", "2.0"), "est2") for s in SEEDS]
    # K = 1 on filters with the recovery from a run-away estimate (source_recovery, beyond the
    # paper), in training and evaluation: the learned agents' failures are run-away estimates
    + [Run("ppo", 1, s, 1_500_000, ("--reward-estimate", "1.0", "--source-recovery"), "est_rec") for s in SEEDS]
    # a network that imitates MI (DAgger): the K = 1 and 2 agents recommended since
    + [DaggerRun("dagger", k, s, 0) for k in (1, 2) for s in SEEDS]
    # one per-robot network imitating MI for any K: the PPO mix above reaches K = 1 in 84-85 %
    + [DaggerSharedRun("dagger-shared", 1, s, 0) for s in SEEDS]
)


def run_command(run: Run, out: Path) -> list[str]:
    """The command that trains (or resumes) ``run`` into ``out``: what its job runs."""
    return [sys.executable, "-m", "slass_lab.cli", "train", *run.argv(out), "--resume"]


def job(run: Run, out: Path, lock_wait_s: float = LOCK_WAIT_S) -> RunJob:
    """``run`` as a job of :mod:`train.sweep`."""
    return RunJob(run.name, tuple(run.argv(out)), str(out), lock_wait_s)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.campaign", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="directory of the runs (on a cluster: a path every node sees)")
    p.add_argument("--only", default="", help="comma-separated run groups or names (e.g. ppo_K2,sac_K1_s0)")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local: a process pool; ray: Ray tasks")
    p.add_argument(
        "--workers", type=int_at_least(1), default=1,
        help="runs at once: local pool processes (1: in order), or the CPUs of a local Ray",
    )  # fmt: skip
    p.add_argument("--address", default=None, help="with --backend ray: the cluster to join (else a local Ray)")
    p.add_argument(
        "--lock-wait", type=finite_float, default=LOCK_WAIT_S,
        help="seconds to wait for a run another trainer holds before failing it",
    )  # fmt: skip
    args = p.parse_args(argv)
    if args.address and args.backend != "ray":
        p.error("--address joins a Ray cluster: it needs --backend ray")
    if args.lock_wait < 0:
        p.error(f"--lock-wait: expected seconds >= 0, got {args.lock_wait}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {out}: is a file, not a folder")
    only = {s for s in args.only.split(",") if s}
    known = {r.group for r in PLAN} | {r.name for r in PLAN}
    if only - known:
        p.error(f"--only: unknown run(s) {sorted(only - known)}; known groups: {sorted({r.group for r in PLAN})}")
    jobs = []
    for run in PLAN:
        if only and run.group not in only and run.name not in only:
            continue
        if (out / run.name / "metadata.json").exists():
            print(f"{run.name}: done", flush=True)
            continue
        print(" ".join(run_command(run, out)[2:]), flush=True)
        jobs.append(job(run, out.resolve(), args.lock_wait))  # absolute: a Ray worker's folder is not ours
    if args.dry_run or not jobs:
        return 0
    try:
        summaries = run_jobs(jobs, args.backend, args.workers, args.address)
    except ValueError as e:  # Ray missing
        p.error(str(e))
    print(summary_table(summaries), flush=True)
    return 1 if any(s["status"] == "failed" for s in summaries) else 0


if __name__ == "__main__":
    raise SystemExit(main())
