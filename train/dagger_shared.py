"""DAgger, shared parameters: one per-robot network, for any team size, learns to act as MI does.

    slass train dagger-shared --team-sizes 1,1,2,3,4,5 --num-robots 1 --seed 0
    python -m train.dagger_shared --help

The recipe of :mod:`train.dagger_central` (Ross, Gordon, Bagnell, AISTATS 2011) with the
network of ``slass train ppo-shared --agent-observation neighbours``: every robot runs the
same network on its own observation (its belief, then the 4 nearest other robots by
estimated distance, in that order, with presence flags: one size for any K, invariant to
the robots' order). Each labelled row is one moving robot at one cycle: its observation and
the direction the paper's MI controller (eqs. 10-12) gives it. The training episodes take
the team sizes of ``--team-sizes`` in turn (a size listed twice gets twice the episodes),
with the particle counts of ``--num-robot-particles`` / ``--num-source-particles`` (None:
the paper's preset for each K, 300 x 300 from K = 3 on, slow; the campaign's runs train on
60 x 60). In rounds 1 .. ``rounds`` the network
drives as it is deployed: with the d_min projection (eq. 12) at MI's 1 m margin and MI's
approach slots near the source from K = 2 on (:func:`train.imitation.learner_options`).

After each round the network is evaluated as it is deployed (with the projection and the
slots from K = 2 on; raw, its robots crowd at the stop ring from K = 4 on) on the fixed
evaluation seeds at every team size: sets ``paper`` / ``random_source`` at ``--num-robots``
and ``paper_K<k>`` / ``random_source_K<k>`` at the others; the score pools them, and the
round with the best score ships. Resume, records and seeds as :mod:`train.dagger_central`.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

from train import dagger_central
from train.flags import arg, parse_args

PROG = "slass train dagger-shared"


@dataclass
class Args(dagger_central.Args):
    """DAgger with one network shared by every robot (any K)."""

    num_robots: int = arg(1, "K of the evaluation sets 'paper' and 'random_source' (one of --team-sizes)")
    team_sizes: str = arg(
        "1,1,2,3,4,5",
        "comma-separated team sizes K of the training episodes, in turn (a size listed twice gets twice the "
        "episodes); every size is evaluated",
    )
    agent_observation: str = arg(
        "neighbours", "per-robot observation: 'neighbours' (the 4 nearest others, any K)", ("neighbours",)
    )

    def __post_init__(self) -> None:
        self.team_sizes = ",".join(part.strip() for part in str(self.team_sizes).split(","))  # "1, 2" is "1,2"


def team_sizes(args: Args) -> list[int]:
    """The K of ``--team-sizes``, repeats kept (they weight the episodes).

    Raises:
        ValueError: naming ``--team-sizes`` for a bad list or one without ``--num-robots``.
    """
    try:
        ks = [int(x) for x in args.team_sizes.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--team-sizes: expected comma-separated integers, got {args.team_sizes!r}") from None
    if not ks or min(ks) < 1:
        raise ValueError(f"--team-sizes: expected positive integers, got {args.team_sizes!r}")
    if args.num_robots not in ks:
        raise ValueError(f"--team-sizes: must include --num-robots ({args.num_robots}), the K of the main evaluation")
    return ks


def check_args(args: Args) -> None:
    """``ValueError`` naming the flag: the DAgger checks, the team sizes, and the training
    and evaluation configs of each."""
    dagger_central.check_args(args)
    from train.envs import check_configs

    for k in dict.fromkeys(team_sizes(args)):
        try:  # the training config of K (the args' particle counts, as episode_configs) and its evaluation's
            check_configs(dataclasses.replace(args, num_robots=k))
        except ValueError as e:
            raise ValueError(f"--team-sizes: K = {k}: {e}") from None


def train(args: Args, argv: list[str] | None = None) -> dict:
    check_args(args)
    return dagger_central.train(args, argv, route="shared", sizes=team_sizes(args), prog=PROG)


def parse(argv: list[str] | None = None) -> Args:
    """The run's config from its flags; exit 2 with the usage line on bad ones."""
    return parse_args(Args, argv, prog=PROG, description=__doc__, check=check_args)


def main(argv: list[str] | None = None) -> int:
    train(parse(argv), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
