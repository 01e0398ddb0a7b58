"""One episode's scenario from a config and its reset options: the validated per-episode
overrides (:func:`check_options`) and the drawn :class:`Scenario` (:func:`draw_scenario`).

Kept apart from :mod:`slass_env.model.scenario` (the geometry and checks that
:mod:`slass_env.model.config` uses), so that the config and the scenario do not import each
other.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from .config import SLASSConfig
from .scenario import (
    OPTION_NAMES,
    RANDOM,
    Scenario,
    check_random_source_feasible,
    check_source,
    check_starts,
    check_starts_clear_of_source,
    draw_random_source,
)

__all__ = ["check_env_options", "check_options", "draw_scenario"]


def check_options(config: SLASSConfig, options: dict | None, *, warn: bool = False) -> dict:
    """Validated reset ``options`` (``source_position``, ``robot_starts``) for ``config``.

    Each value is checked as the config's field is (``ValueError`` naming it); ``None``
    values and missing keys mean "as the config says". Returns the resolved
    ``source_position`` (a (2,) array or ``"random"``) and, when given, ``robot_starts``.
    Nothing is drawn. ``warn``: warn about unknown keys (the env adapters do, once a reset).
    """
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict, got {type(options).__name__}")
    unknown = sorted(set(options) - set(OPTION_NAMES))
    if unknown and warn:  # other tools' options pass through (PettingZoo's API test sends some); say so
        warnings.warn(f"ignoring unknown reset option(s) {unknown}; SLASS reads {list(OPTION_NAMES)}", stacklevel=3)
    out: dict = {}
    starts = np.array(config.robot_starts)
    if options.get("robot_starts") is not None:
        out["robot_starts"] = np.array(check_starts("robot_starts", options["robot_starts"], config.num_robots))
        starts = out["robot_starts"]
    source = options.get("source_position")
    source = config.source_position if source is None else source
    if isinstance(source, str) and source == RANDOM:
        check_random_source_feasible(config.area, starts, config.source_min_distance, config.stop_radius)
        out["source_position"] = RANDOM
    else:
        src = np.array(check_source("source_position", source, config.area))
        check_starts_clear_of_source(starts, src, config.stop_radius)
        out["source_position"] = src
    return out


def check_env_options(
    config: SLASSConfig, options: Sequence[dict | None], envs: Sequence[int], *, warn: bool = False
) -> list[dict]:
    """:func:`check_options` of each ``options[j]`` (env ``envs[j]``): the resolved options, or a
    ``ValueError`` naming the env and the option for the first bad one; ``warn``: warn once
    about unknown keys (a mistyped option would be ignored), as the single env's reset does."""
    resolved = []
    for n, opts in zip(envs, options):
        try:
            resolved.append(check_options(config, opts))
        except ValueError as e:
            raise ValueError(f"env {n}: {e}") from None
    unknown = sorted({key for opts in options if opts for key in opts} - set(OPTION_NAMES)) if warn else []
    if unknown:
        warnings.warn(f"ignoring unknown reset option(s) {unknown}; SLASS reads {list(OPTION_NAMES)}", stacklevel=3)
    return resolved


def draw_scenario(config: SLASSConfig, rng: np.random.Generator, options: dict | None = None) -> Scenario:
    """The scenario of one episode of ``config``.

    ``options`` are reset options as :func:`check_options` resolved them (``source_position``:
    an (x, y) pair or ``"random"``; ``robot_starts``: K pairs); whatever they leave out comes
    from the config. They are not checked again here: the env adapters check them once, at
    ``reset``, before anything changes. A random source is drawn from ``rng``
    (:func:`draw_random_source`); a fixed one draws nothing.
    """
    opts = options or {}
    starts = opts.get("robot_starts", np.array(config.robot_starts, dtype=float))
    source = opts.get("source_position", config.source_position)
    if isinstance(source, str):
        source = draw_random_source(config.area, starts, config.source_min_distance, rng)
    return Scenario(np.array(starts, dtype=float), np.array(source, dtype=float))
