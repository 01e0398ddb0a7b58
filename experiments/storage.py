"""Result files of a sweep: one CSV per finished trial, written atomically, so that a
sweep killed at any moment resumes without redoing or losing a finished trial.

Layout of ``--out DIR``::

    trials/<key>.csv          rows of one finished trial (written to a temp file, then renamed)
    trials/<key>.error.json   a trial that raised: its error and traceback
    results.csv               all trials' rows, assembled at the end
    summary.md, summary.json  the summary table
    fig1_trajectories.png, fig2a_rmse.png, ...
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from .trials import BASE_COLUMNS, TrialSpec


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temp file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def columns_for(robots: int) -> list[str]:
    cols = list(BASE_COLUMNS)
    for r in range(robots):
        cols += [f"distance_{r}", f"x_{r}", f"y_{r}"]
    return cols


def rows_to_csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({c: row.get(c, "") for c in columns})
    return buf.getvalue()


class TrialStore:
    """Per-trial files under ``out/trials``."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.dir = self.out / "trials"
        self.dir.mkdir(parents=True, exist_ok=True)

    def csv_path(self, spec: TrialSpec) -> Path:
        return self.dir / f"{spec.key}.csv"

    def error_path(self, spec: TrialSpec) -> Path:
        return self.dir / f"{spec.key}.error.json"

    def is_done(self, spec: TrialSpec) -> bool:
        return self.csv_path(spec).exists() or self.error_path(spec).exists()

    def save(self, result: dict) -> None:
        spec = TrialSpec(**result["spec"])
        if "error" in result:
            atomic_write_text(self.error_path(spec), json.dumps(result, indent=2))
        else:
            atomic_write_text(self.csv_path(spec), rows_to_csv(result["rows"], columns_for(spec.robots)))

    def load_rows(self, spec: TrialSpec) -> list[dict] | None:
        path = self.csv_path(spec)
        if not path.exists():
            return None
        with open(path, newline="") as f:
            return [_typed(row) for row in csv.DictReader(f)]

    def load_error(self, spec: TrialSpec) -> dict | None:
        path = self.error_path(spec)
        return json.loads(path.read_text()) if path.exists() else None


_INT_COLS = {
    "robots",
    "trial",
    "seed",
    "max_cycles",
    "cycle",
    "planned_feasible",
    "done",
    "success",
    "cycles_to_finish",
}


def _typed(row: dict) -> dict:
    out = {}
    for key, value in row.items():
        if key == "policy":
            out[key] = value
        elif key in _INT_COLS:
            out[key] = int(value)
        else:
            out[key] = float(value)
    return out
