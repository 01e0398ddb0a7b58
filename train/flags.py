"""Flags from a dataclass: one ``--flag-name`` per field, its one-line doc as the help, and
range checks for the numeric ones.

A script's config is a dataclass whose fields are made with :func:`arg`; its bases are the
shared sections (:mod:`train.args`), and ``--help`` lists the fields in one group per
section. :func:`parse_args` turns ``argv`` into an instance, rejecting bad values with
argparse's exit code 2 and usage line before anything runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import types
import typing
from collections.abc import Callable
from dataclasses import field
from pathlib import Path
from typing import Any


def arg(default: Any, help: str, choices: tuple | None = None) -> Any:
    """A dataclass field with its one-line doc (shown by ``--help``) and optional choices."""
    return field(default=default, metadata={"help": help, "choices": choices})


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _optional(conv: Callable) -> Callable:
    def parse(text: str):
        return None if text.lower() in ("none", "null", "") else conv(text)

    parse.__name__ = getattr(conv, "__name__", "value")
    return parse


def _sections(cls: type) -> list[tuple[str, list[str]]]:
    """``(title, field names)`` per section: each field goes to the class that first declares
    it (a script may override a section's default), in the order of ``cls``'s bases (a
    section's own bases before it), the script's own fields last."""
    order: list[type] = []

    def visit(c: type) -> None:  # a section's bases before it, in the order they are listed
        for base in c.__bases__:
            if dataclasses.is_dataclass(base):
                visit(base)
        if c not in order:
            order.append(c)

    visit(cls)
    owner: dict[str, type] = {}
    for c in reversed(cls.__mro__):
        for name in c.__dict__.get("__annotations__", {}):
            owner.setdefault(name, c)
    out = []
    for c in order:
        names = [f.name for f in dataclasses.fields(cls) if owner.get(f.name) is c]
        if names:
            title = (c.__doc__ or c.__name__).strip().splitlines()[0].rstrip(".")
            out.append((title, names))
    return out


def build_parser(cls: type, prog: str, description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser with one ``--flag-name`` per field of dataclass ``cls``."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for title, names in _sections(cls):
        group = parser.add_argument_group(title)
        for name in names:
            f = fields[name]
            tp, optional = _unwrap_optional(hints[name])
            flag = "--" + name.replace("_", "-")
            help_ = f.metadata.get("help", "")
            if tp is bool:
                bool_flag = argparse.BooleanOptionalAction
                group.add_argument(flag, dest=name, action=bool_flag, default=f.default, help=help_)
                continue
            nargs = None
            if typing.get_origin(tp) in (tuple, list):
                nargs = "+"
                tp = typing.get_args(tp)[0]
            choices = f.metadata.get("choices")
            group.add_argument(
                flag,
                dest=name,
                type=_optional(tp) if optional else tp,
                nargs=nargs,
                default=f.default,
                choices=choices,
                metavar=None if choices else name.upper(),
                help=help_,
            )
    return parser


#: Ranges of the numeric flags shared by the training scripts: (low, high, low inclusive?).
#: A value outside is rejected by the parser (exit code 2, usage line) before anything runs.
FLAG_RANGES = {
    "seed": (0, None, True),
    "total_timesteps": (1, None, True),
    "checkpoint_freq": (0, None, True),
    "num_robots": (1, None, True),
    "num_robot_particles": (1, None, True),
    "num_source_particles": (1, None, True),
    "max_cycles": (1, None, True),
    "eval_freq": (0, None, True),
    "n_eval_episodes": (0, None, True),
    "n_eval_random_source": (0, None, True),
    "eval_num_robot_particles": (1, None, True),
    "eval_num_source_particles": (1, None, True),
    "paper_source_fraction": (0.0, 1.0, True),
    "source_min_distance": (0.0, None, True),
    "num_envs": (1, 1000, True),
    "learning_rate": (0.0, None, False),
    "n_steps": (1, None, True),
    "batch_size": (1, None, True),
    "n_epochs": (1, None, True),
    "gamma": (0.0, 1.0, False),
    "gae_lambda": (0.0, 1.0, False),
    "clip_range": (0.0, None, False),
    "ent_coef": (0.0, None, True),
    "vf_coef": (0.0, None, True),
    "max_grad_norm": (0.0, None, False),
    "buffer_size": (1, None, True),
    "learning_starts": (0, None, True),
    "tau": (0.0, 1.0, False),
    "train_freq": (1, None, True),
    "gradient_steps": (1, None, True),
    "net_arch": (1, None, True),
}


def check_ranges(args: Any) -> None:
    """``ValueError`` naming the flag when a value is outside :data:`FLAG_RANGES` or not finite."""
    for name, (low, high, inclusive) in FLAG_RANGES.items():
        value = getattr(args, name, None)
        if value is None or isinstance(value, str):
            continue
        for v in value if isinstance(value, (tuple, list)) else (value,):
            flag = "--" + name.replace("_", "-")
            if not math.isfinite(v):
                raise ValueError(f"{flag} must be finite, got {v!r}")
            if (v < low) if inclusive else (v <= low):
                raise ValueError(f"{flag} must be {'>=' if inclusive else '>'} {low}, got {v!r}")
            if high is not None and v > high:
                raise ValueError(f"{flag} must be <= {high}, got {v!r}")


#: ``--ship-as``: a model name in ``policies/learned/models`` (no folder, no path).
SHIP_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def check_paths(args: Any) -> None:
    """``ValueError`` naming the flag for an ``--out`` that is a file and a ``--ship-as`` that is
    not a plain model name (it is written to ``policies/learned/models/<name>.pt``), before training."""
    out = getattr(args, "out", None)
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"--out {out}: is a file, not a folder")
    ship_as = getattr(args, "ship_as", None)
    if ship_as is not None and (not SHIP_NAME.fullmatch(ship_as) or ship_as.endswith((".pt", ".json", ".zip"))):
        raise ValueError(f"--ship-as must be a model name (letters, digits, _ . -; no folder or suffix): {ship_as!r}")


def check_choices(args: Any) -> None:
    """``ValueError`` naming the flag when a field with choices (:func:`arg`) has another value."""
    for f in dataclasses.fields(args):
        choices = f.metadata.get("choices")
        if choices and getattr(args, f.name) not in choices:
            flag = "--" + f.name.replace("_", "-")
            raise ValueError(f"{flag} must be one of {list(choices)}, got {getattr(args, f.name)!r}")


def parse_args(
    cls: type,
    argv: list[str] | None,
    prog: str,
    description: str | None = None,
    check: Callable[[Any], Any] | None = None,
) -> Any:
    """Parse ``argv`` into an instance of dataclass ``cls``.

    argparse exits 2 on bad flags; values out of range (:data:`FLAG_RANGES`), or for which
    ``check(args)`` raises ``ValueError`` (e.g. an invalid environment configuration), exit 2
    as well, with the usage line, before anything is written.
    """
    parser = build_parser(cls, prog, description)
    values = vars(parser.parse_args(argv))
    for f in dataclasses.fields(cls):
        if isinstance(f.default, tuple) and isinstance(values[f.name], list):
            values[f.name] = tuple(values[f.name])
    args = cls(**values)
    try:
        check_ranges(args)
        check_paths(args)
        if check is not None:
            check(args)
    except ValueError as e:
        parser.error(str(e))
    return args
