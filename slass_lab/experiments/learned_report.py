"""Learned agents against the scripted policies, over training seeds: tables and learning curves.

    python -m slass_lab.experiments.learned_report --results results/learned_paper results/learned_random \\
        --runs runs/v2 --out docs/learned

``--results`` are ``slass compare`` output folders (their ``results.csv``: one row per trial
and cycle) whose policies include learned agents given by path,
``sb3:runs/v2/ppo_K2_s0/best_model.pt``: the run folder's name ``<group>_s<seed>`` makes the
agent's group (``ppo_K2``) and training seed. Per trial: success, cycles to finish (of the
successes), final source error, cycles with two true robots closer than d_min, mean
decision time. Per (group, K, source setting): the success rate (mean) and the IQM of the
others, each with its 95 % two-level bootstrap CI over training seeds and trials
(:mod:`slass_lab.experiments.rl_stats`). ``--runs`` adds the learning curves: the success rate on the
fixed evaluation seeds vs env steps, mean and 95 % CI over seeds, one PNG per K.

Writes ``report.md``, ``report.json``, ``learning_curves_K<k>.png`` and, for
random-source results, ``success_map_K<k>.png`` (each trial's source coloured by the share
of seeds that reached it) into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import shlex
import sys
from collections import defaultdict
from functools import cache
from pathlib import Path

import numpy as np

from .folders import output_dir
from .rl_stats import iqm, mean, seed_trial_bootstrap
from .trials import split_sb3_option

RUN_NAME = re.compile(r"(?P<group>[A-Za-z0-9_\-]+)_s(?P<seed>\d+)$")
D_MIN = 4.0


def agent_of(policy: str) -> tuple[str, int]:
    """(group, training seed) of a compare policy spec; a scripted policy is its own group, seed 0."""
    name, _, option = policy.partition(":")
    if name == "sb3" and option:
        option, suffix = split_sb3_option(option)  # "+project": its own group
        suffix = "".join(sorted(f"+{part}" for part in suffix.split("+")[1:]))  # in any order, one group
        run = Path(option).parent.name if Path(option).suffix else Path(option).name
        m = RUN_NAME.match(run)
        if m:
            return m["group"] + suffix, int(m["seed"])
        return Path(option).stem + suffix, 0
    return policy, 0


@cache  # once per (group, K), not per trial: the recommendation is a file read
def named(group: str, robots: int) -> str:
    """``group``, but ``learned`` (``slass compare --policies learned``, whose agent changes as
    ``policies/learned/models/recommended.json`` does) as ``learned=<model>``: the model recommended for
    ``robots`` when the report runs, so a report says which agent its "learned" rows are (make
    the report right after the comparison)."""
    if group != "learned":
        return group
    from policies.learned.names import recommended_model

    try:
        return f"learned={recommended_model(robots)}"
    except ValueError:  # no agent recommended for this K
        return group


def read_trials(results_csv: Path) -> list[dict]:
    """One dict per trial of a compare ``results.csv``."""
    trials: dict[tuple, dict] = {}
    with open(results_csv, newline="") as f:
        for row in csv.DictReader(f):
            key = (row["policy"], int(row["robots"]), int(row["trial"]))
            t = trials.setdefault(key, {"policy": key[0], "robots": key[1], "trial": key[2], "close": 0, "dec": []})
            sep = float(row["min_separation"])
            t["close"] += int(math.isfinite(sep) and sep < D_MIN)
            t["dec"].append(float(row["decision_ms"]))
            t["success"] = int(row["success"])
            t["cycles"] = int(row["cycles_to_finish"])
            t["error"] = float(row["source_error"])
            t["source"] = (float(row["source_x"]), float(row["source_y"]))
    for t in trials.values():
        t["decision_ms"] = float(np.mean(t.pop("dec")))
    return list(trials.values())


def summarise(trials: list[dict], setting: str) -> list[dict]:
    """One row per (group, K): the statistics over seeds and trials."""
    cells: dict[tuple, dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for t in trials:
        group, seed = agent_of(t["policy"])
        cells[(named(group, t["robots"]), t["robots"])][seed].append(t)
    rows = []
    for (group, k), by_seed in sorted(cells.items(), key=lambda c: (c[0][1], c[0][0])):
        seeds = [by_seed[s] for s in sorted(by_seed)]

        def stat(field, fn, only_success=False, seeds=seeds):
            values = [np.array([t[field] for t in ts if t["success"] or not only_success]) for ts in seeds]
            return seed_trial_bootstrap(values, fn)

        rows.append(
            {
                "setting": setting,
                "group": group,
                "robots": k,
                "seeds": sorted(by_seed),
                "trials_per_seed": [len(ts) for ts in seeds],
                "success_rate": stat("success", mean),
                "per_seed_success": [float(np.mean([t["success"] for t in ts])) for ts in seeds],
                "cycles_to_finish_iqm": stat("cycles", iqm, only_success=True),
                "final_error_iqm_m": stat("error", iqm),
                "close_cycles_per_trial": stat("close", mean),
                "decision_ms": stat("decision_ms", mean),
            }
        )
    return rows


def learning_curves(runs: Path) -> dict[str, dict]:
    """{group: {"steps": [...], "paper": [[per seed]], "random": [[per seed]]}} from the runs' eval histories."""
    curves: dict[str, dict] = {}
    for meta in sorted(runs.glob("*/metadata.json")) + sorted(runs.glob("*/checkpoints/state.json")):
        run = meta.parent if meta.name == "metadata.json" else meta.parent.parent
        m = RUN_NAME.match(run.name)
        if not m or (meta.name == "state.json" and (run / "metadata.json").exists()):
            continue
        data = json.loads(meta.read_text())
        history = data.get("eval_history") or (data.get("eval") or {}).get("history") or []
        c = curves.setdefault(m["group"], {"seeds": {}})
        c["seeds"][int(m["seed"])] = [
            (h["timestep"], h.get("paper", {}).get("success_rate"), h.get("random_source", {}).get("success_rate"))
            for h in history
        ]
    return curves


def plot_curves(curves: dict[str, dict], out: Path) -> list[Path]:
    """One PNG per K: success vs env steps, mean and 95 % bootstrap CI over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_k: dict[int, list[str]] = defaultdict(list)
    for group in curves:
        m = re.search(r"_K(\d+)$", group)
        by_k[int(m[1]) if m else 0].append(group)
    written = []
    for k, groups in sorted(by_k.items()):
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
        for ax, (col, title) in zip(axes, ((1, "the paper's source"), (2, "random sources")), strict=True):
            for group in sorted(groups):
                seeds = curves[group]["seeds"]
                steps = sorted({h[0] for hs in seeds.values() for h in hs})
                ys = [[dict((h[0], h[col]) for h in hs).get(s) for hs in seeds.values()] for s in steps]
                pts = [(s, [v for v in y if v is not None]) for s, y in zip(steps, ys, strict=True)]
                pts = [(s, v) for s, v in pts if v]
                if not pts:
                    continue
                x = np.array([p[0] for p in pts])
                ci = np.array([seed_trial_bootstrap([np.array(v)], mean, 500) for _, v in pts])
                ax.plot(x, ci[:, 0], label=f"{group} ({len(seeds)} seeds)")
                ax.fill_between(x, ci[:, 1], ci[:, 2], alpha=0.25)
            ax.set_title(f"K = {k}: {title}")
            ax.set_xlabel("env steps")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("success rate (evaluation seeds)")
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        path = out / f"learning_curves_K{k}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_success_maps(trials: list[dict], out: Path, name: str) -> list[Path]:
    """Per K, one panel per policy group: each trial's source, coloured by the share of the
    group's seeds that reached it (where the learned agents still fail)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_k: dict[int, dict[str, dict[int, list]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for t in trials:
        by_k[t["robots"]][named(agent_of(t["policy"])[0], t["robots"])][t["trial"]].append(t)
    written = []
    for k, groups in sorted(by_k.items()):
        names = sorted(groups)
        fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.6), squeeze=False)
        for ax, group in zip(axes[0], names, strict=True):
            pts = [(ts[0]["source"], np.mean([t["success"] for t in ts])) for ts in groups[group].values()]
            xy = np.array([p[0] for p in pts])
            share = np.array([p[1] for p in pts])
            sc = ax.scatter(xy[:, 0], xy[:, 1], c=share, cmap="RdYlGn", vmin=0, vmax=1, s=18, edgecolors="k", lw=0.3)
            ax.set_title(f"{group}: {100 * share.mean():.0f} %", fontsize=9)
            ax.set_xlim(0, 150)
            ax.set_ylim(0, 150)
            ax.set_aspect("equal")
        fig.colorbar(sc, ax=axes[0].tolist(), shrink=0.8, label="share of seeds that succeeded")
        fig.suptitle(f"K = {k}: success by source position ({name})", fontsize=10)
        path = out / f"success_map_K{k}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written


def _fmt(stat: tuple[float, float, float], pct: bool = False, digits: int = 1) -> str:
    point, low, high = stat
    if not math.isfinite(point):
        return "n/a"
    if pct:
        return f"{100 * point:.0f} % [{100 * low:.0f}, {100 * high:.0f}]"
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown(rows: list[dict]) -> str:
    lines = [
        "| source | K | policy | seeds | success (mean) | cycles to finish (IQM) | final error m (IQM) "
        "| cycles < d_min per trial | decision ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['setting']} | {r['robots']} | {r['group']} | {len(r['seeds'])} | {_fmt(r['success_rate'], True)} "
            f"| {_fmt(r['cycles_to_finish_iqm'])} | {_fmt(r['final_error_iqm_m'], digits=2)} "
            f"| {_fmt(r['close_cycles_per_trial'], digits=2)} | {_fmt(r['decision_ms'], digits=2)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m slass_lab.experiments.learned_report", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--results",
        nargs="+",
        required=True,
        help="slass compare output folders; a trial (policy, K, index, source setting) in a later folder replaces "
        "the same trial of an earlier one",
    )
    p.add_argument("--runs", default=None, help="training runs folder (learning curves)")
    p.add_argument("--out", required=True, help="output folder")
    args = p.parse_args(argv)
    latest: dict[str, dict[tuple, dict]] = defaultdict(dict)
    for folder in map(Path, args.results):
        csv_path, summary = folder / "results.csv", folder / "summary.json"
        if not csv_path.is_file() or not summary.is_file():
            p.error(f"--results: {folder} is not a finished slass compare output (results.csv, summary.json)")
        try:
            setting = json.loads(summary.read_text())["meta"].get("source_setting") or "paper"
            trials = read_trials(csv_path)
        except (ValueError, KeyError, TypeError, AttributeError) as e:  # JSON or CSV not a compare output's
            p.error(f"--results: {folder} is not a readable slass compare output ({type(e).__name__}: {e})")
        if not trials:
            p.error(f"--results: {folder}/results.csv holds no trial")
        setting = "paper" if setting in (None, "paper") else str(setting)
        for t in trials:  # a later folder's run of the same trial wins
            latest[setting][(t["policy"], t["robots"], t["trial"])] = t
    if args.runs is not None and not Path(args.runs).is_dir():
        p.error(f"--runs: {args.runs} is not a folder of training runs")
    by_setting = {setting: list(trials.values()) for setting, trials in latest.items()}
    # the seeds of one group may come from several folders: pooled per source setting
    rows = [row for setting, trials in by_setting.items() for row in summarise(trials, setting)]
    random_trials = by_setting.get("random", [])
    out = output_dir(p, args.out)
    figures = plot_curves(learning_curves(Path(args.runs)), out) if args.runs else []
    if random_trials:
        figures += plot_success_maps(random_trials, out, "random sources")
    command = "python -m slass_lab.experiments.learned_report " + shlex.join(sys.argv[1:] if argv is None else argv)
    (out / "report.json").write_text(json.dumps({"rows": rows, "command": command}, indent=1))
    (out / "report.md").write_text(markdown(rows) + "\n")
    print(markdown(rows))
    for f in figures:
        print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
