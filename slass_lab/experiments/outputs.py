"""A sweep's outputs from its trial files: results.csv, summary.json, summary.md, figures.

Every cell of the grid is in the summary, with its finished trials' statistics, its
number of failed trials and the first failure's error line.
"""

from __future__ import annotations

import json
from pathlib import Path

from .identity import model_fingerprint
from .storage import TrialStore, atomic_write_text, columns_for, rows_to_csv
from .trials import TrialSpec, model_of


def collect(specs: list[TrialSpec], out: Path, store: TrialStore | None = None) -> tuple[dict, dict]:
    """Rows of the finished trials grouped by (policy, K), and the failed trials' records."""
    store = store or TrialStore(out)
    cells: dict = {}
    errors: dict = {}
    for s in specs:
        cells.setdefault((s.policy, s.robots), [])
        rows = store.load_rows(s)
        if rows is not None:
            cells[(s.policy, s.robots)].append(rows)
            continue
        err = store.load_error(s)
        error = err["error"] if err is not None else "no result (the trial file is missing or was rejected)"
        errors.setdefault((s.policy, s.robots), []).append({"trial": s.trial, "seed": s.seed, "error": error})
    return cells, errors


def first_line(text: str, limit: int = 160) -> str:
    line = (text.strip().splitlines() or [""])[0]
    return line if len(line) <= limit else line[: limit - 3] + "..."


def model_record(policy: str, robots: int) -> dict | None:
    """The file a learned-agent cell loaded (absolute) and the fingerprint of its files (the
    SHA-256 of the weights and the JSON together, :func:`slass_lab.experiments.identity.model_fingerprint`;
    None for a scripted policy): ``learned`` names which agent it was."""
    from policies.learned.names import resolve_model_path

    model = model_of(policy, robots)
    if model is None:
        return None
    try:
        return {"file": str(resolve_model_path(model).resolve()), "fingerprint": model_fingerprint(model)}
    except OSError as e:  # replaced or removed since its trials ran: say so, keep the summary
        return {"file": str(model), "fingerprint": None, "error": str(e)}


def build_summary(cells: dict, errors: dict, cycles: int, meta: dict) -> dict:
    """summary.json's content: every cell, in the order (K, policy)."""
    from slass_env.model.config import SLASSConfig

    from .summary import summarise_cell

    d_min = SLASSConfig().d_min
    summary: dict = {"meta": meta, "cells": []}
    for policy, k in sorted(cells, key=lambda c: (c[1], c[0])):
        trials = cells[(policy, k)]
        errs = errors.get((policy, k), [])
        summary["cells"].append(
            {
                "policy": policy,
                "robots": k,
                "stats": summarise_cell(trials, cycles, d_min) if trials else {"trials": 0},
                "errors": len(errs),
                "first_error": f"trial {errs[0]['trial']}: {first_line(errs[0]['error'])}" if errs else "",
                "error_details": errs,
            }
        )
        model = model_record(policy, k)
        if model is not None:
            summary["cells"][-1]["model"] = model
    return summary


def write_outputs(specs: list[TrialSpec], out: Path, cycles: int, meta: dict) -> dict:
    """results.csv, summary.json, summary.md and the figures, from the trial files."""
    from .plots import write_figures
    from .summary import markdown_table

    out = Path(out)
    cells, errors = collect(specs, out)
    max_k = max((k for _, k in cells), default=1)
    all_rows = [r for key in sorted(cells) for t in cells[key] for r in t]
    atomic_write_text(out / "results.csv", rows_to_csv(all_rows, columns_for(max_k)))
    summary = build_summary(cells, errors, cycles, meta)
    summary["failed_trials"] = sum(c["errors"] for c in summary["cells"])
    figures = write_figures({key: t for key, t in cells.items() if t}, out, cycles)
    summary["figures"] = [str(p) for p in figures]
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    md = [
        "# slass compare summary",
        "",
        f"{meta['trials']} trials per cell, {cycles} cycles, base seed {meta['seed']}; source: {meta['source']}; "
        "95 % bootstrap confidence intervals in brackets.",
        "",
        markdown_table(summary),
        "",
    ]
    if summary["failed_trials"]:
        md += [
            f"**{summary['failed_trials']} trial(s) failed** (records in `trials/*.error.json`); "
            "run the same command again to retry them.",
            "",
        ]
    models = [c for c in summary["cells"] if "model" in c]
    if models:
        md += [
            "Learned agents (the file each cell loaded, and the SHA-256 fingerprint of its weights and JSON together):",
            "",
        ]
        md += [
            f"- {c['policy']} (K = {c['robots']}): `{c['model']['file']}`, {c['model']['fingerprint']}" for c in models
        ]
        md += [""]
    md += [f"![{p.stem}]({p.name})" for p in figures]
    atomic_write_text(out / "summary.md", "\n".join(md) + "\n")
    return summary
