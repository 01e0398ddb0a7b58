"""Validation of a trial file before a resume uses it.

A trial CSV is used only if it is complete text with the expected header, every row parses
and belongs to the file's trial (policy, K, trial, seed, cycles, trial id, source), the
cycles run 0..n without a gap, and the last row is the trial's end: ``done`` and either a
success or the cycle limit. Anything else (garbage bytes, a file cut mid-row, an empty
file, a file cut at a line boundary, rows of another trial) raises :class:`BadTrialFile`.
"""

from __future__ import annotations

import csv
import io
import math

from .trials import TrialSpec


class BadTrialFile(ValueError):
    """A trial file that must not be used; the message says why."""


INT_COLUMNS = frozenset(
    {"robots", "trial", "seed", "max_cycles", "cycle", "planned_feasible", "done", "success", "cycles_to_finish"}
)
STR_COLUMNS = frozenset({"policy", "trial_id"})


def typed(row: dict) -> dict:
    """A CSV row with its numbers parsed (``ValueError`` for a bad or missing value)."""
    out: dict = {}
    for key, value in row.items():
        if value is None:
            raise ValueError(f"column {key!r} is missing")
        if key in STR_COLUMNS:
            out[key] = value
        elif key in INT_COLUMNS:
            out[key] = int(value)
        else:
            out[key] = float(value)
    return out


def _identity_mismatch(row: dict, spec: TrialSpec) -> str | None:
    expected = {
        "policy": spec.policy,
        "robots": spec.robots,
        "trial": spec.trial,
        "seed": spec.seed,
        "max_cycles": spec.max_cycles,
        "trial_id": spec.trial_id,
    }
    if spec.source is not None:
        expected.update(source_x=spec.source[0], source_y=spec.source[1])
    for column, want in expected.items():
        got = row[column]
        if isinstance(want, float) and math.isclose(got, want, rel_tol=0, abs_tol=1e-9):
            continue
        if got != want:
            return f"{column} is {got!r}, this trial's is {want!r}"
    return None


def parse_trial_csv(raw: bytes, spec: TrialSpec, columns: list[str]) -> list[dict]:
    """The rows of a trial file's bytes, validated against ``spec`` (see the module)."""
    if not raw:
        raise BadTrialFile("empty file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadTrialFile(f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    if not text.endswith("\n"):
        raise BadTrialFile("cut mid-row (no newline at the end)")
    try:
        lines = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as e:
        raise BadTrialFile(f"not a CSV file: {e}") from None
    if lines[0] != columns:
        raise BadTrialFile(f"unexpected header {lines[0][:4]}... ({len(lines[0])} columns, expected {len(columns)})")
    if len(lines) < 2:
        raise BadTrialFile("no rows")
    rows = []
    for lineno, fields in enumerate(lines[1:], start=2):
        if len(fields) != len(columns):
            raise BadTrialFile(f"line {lineno}: {len(fields)} fields, expected {len(columns)}")
        try:
            row = typed(dict(zip(columns, fields)))
        except ValueError as e:
            raise BadTrialFile(f"line {lineno}: {e}") from None
        problem = _identity_mismatch(row, spec)
        if problem:
            raise BadTrialFile(f"line {lineno} belongs to another trial: {problem}")
        if row["cycle"] != lineno - 2:
            raise BadTrialFile(f"line {lineno}: cycle {row['cycle']}, expected {lineno - 2}")
        rows.append(row)
    last = rows[-1]
    if any(r["done"] for r in rows[:-1]) or not last["done"]:
        raise BadTrialFile(f"truncated: the last row (cycle {last['cycle']}) is not the trial's end")
    if not (last["success"] == 1 or last["cycle"] == spec.max_cycles):
        raise BadTrialFile(
            f"truncated: the last row (cycle {last['cycle']}) is neither a success nor the cycle limit "
            f"({spec.max_cycles})"
        )
    if any((r["success"], r["cycles_to_finish"]) != (last["success"], last["cycle"]) for r in rows):
        raise BadTrialFile("rows disagree on the trial's outcome (success, cycles_to_finish)")
    return rows
