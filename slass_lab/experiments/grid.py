"""The plan of a sweep: its (policy, K) cells, each trial's source and seed, checked before
any trial runs.

Every check that can fail without running a trial happens here (unknown policies, a model
file that is missing or unreadable, an sb3 agent trained for another K, a source outside
the area), so a bad command exits 2 having started nothing.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from .trials import TrialSpec, paper_config, policy_identity, sb3_option, trial_config, trial_seed

#: The third word of the seed sequence of trial i's random source (base seed, i, this).
SOURCE_STREAM = 0x50C3

#: Random sources keep their distance from the starts of a team this large (the 5 m start
#: lattice of 10 robots spans 15 m x 15 m), whatever K the grid has.
SOURCE_REFERENCE_K = 10

#: The paper's grid (``--paper`` / ``--quick``).
PAPER_CELLS = [("mi", 1), ("mi", 2), ("mi", 3), ("flocking", 2), ("two-stage", 2)]


def parse_policies(text: str) -> list[str]:
    """Comma-separated policy specs, each once, in the order given."""
    from policies.registry import available

    specs = list(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
    if not specs:
        raise ValueError("--policies: give at least one policy")
    for s in specs:
        name, _, option = s.partition(":")
        if name not in available():
            raise ValueError(f"--policies: unknown policy {name!r}; available: {available()}")
        if name == "sb3":  # a model, and only known suffixes (+project, +project=M, +approach)
            try:
                sb3_option(option)
            except ValueError as e:
                raise ValueError(f"--policies: {e}") from None
        if option and name != "sb3":
            raise ValueError(f"--policies: policy spec {s!r}: only sb3 takes an option")
    return specs


def parse_robots(text: str) -> list[int]:
    """Comma-separated positive integers, each once, in the order given."""
    try:
        robots = list(dict.fromkeys(int(r) for r in text.split(",") if r.strip()))
    except ValueError:
        raise ValueError(f"--robots: expected comma-separated integers, got {text!r}") from None
    if not robots or min(robots) < 1:
        raise ValueError(f"--robots: expected positive integers, got {text!r}")
    return robots


def trial_sources(
    setting: str | tuple[float, float] | None, base_seed: int, trials: int, robots: list[int], cycles: int
) -> list[tuple[float, float] | None]:
    """Trial i's source, the same under every policy and K (common random numbers).

    ``None``: the config's (the paper's) source for every trial. ``(x, y)``: that source.
    ``"random"``: for trial i, a source uniform over the area at least
    ``source_min_distance`` from every start of a team of :data:`SOURCE_REFERENCE_K`
    robots (or of the grid's largest K, if larger), drawn from the seed sequence
    (base seed, i, :data:`SOURCE_STREAM`). The reference team does not depend on the grid,
    so separate sweeps (``--robots 1,2`` and ``--robots 3``) meet the same sources.
    """
    if setting is None:
        return [None] * trials
    if not isinstance(setting, str):
        src = (float(setting[0]), float(setting[1]))
        for k in robots:  # validated as a config field is (area, stop radius): exit 2 on failure
            trial_config(k, cycles, src)
        return [src] * trials
    from slass_env.model.scenario import check_random_source_feasible, default_starts, draw_random_source

    k_ref = max(SOURCE_REFERENCE_K, max(robots))
    config = paper_config(max(robots), cycles)
    starts = np.array(default_starts(k_ref), dtype=float)
    check_random_source_feasible(config.area, starts, config.source_min_distance, config.stop_radius)
    out: list[tuple[float, float] | None] = []
    for i in range(trials):
        rng = np.random.default_rng(np.random.SeedSequence([int(base_seed), int(i), SOURCE_STREAM]))
        x, y = draw_random_source(config.area, starts, config.source_min_distance, rng)
        out.append((float(x), float(y)))
    return out


def trial_specs(
    cells: list[tuple[str, int]],
    trials: int,
    cycles: int,
    seed: int,
    source: str | tuple[float, float] | None = None,
) -> list[TrialSpec]:
    """Every trial of the grid, each once; builds and checks every cell's policy
    (``ValueError`` / ``OSError`` before anything runs)."""
    cells = list(dict.fromkeys(cells))
    sources = trial_sources(source, seed, trials, sorted({k for _, k in cells}), cycles)
    specs = []
    for policy, k in cells:
        built, policy_id = policy_identity(policy, k)
        config = built.episode_config(trial_config(k, cycles, sources[0]))  # the belief the policy reads
        built.check(config)  # e.g. a learned agent trained for another K
        specs += [
            TrialSpec(policy, k, i, trial_seed(seed, i), cycles, source=sources[i], policy_id=policy_id)
            for i in range(trials)
        ]
    return sorted(specs)


def describe_source(setting: str | tuple[float, float] | None) -> str:
    """The source setting in words, for the summary."""
    if setting is None:
        x, y = cast(tuple[float, float], paper_config(2, 1).source_position)  # the paper's: a pair
        return f"the paper's fixed source ({x:g}, {y:g})"
    if isinstance(setting, str):
        return (
            "a random source per trial (the same for every policy and K: seed sequence of the base seed, "
            "the trial and a constant; uniform over the area, >= source_min_distance from every start "
            "of the largest K)"
        )
    return f"a fixed source ({setting[0]:g}, {setting[1]:g})"
