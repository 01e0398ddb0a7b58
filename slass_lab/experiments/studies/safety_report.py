"""The table and the figure of the safety study (:mod:`.safety`): the paper's separation rule against
the chance constraint, per policy, K and source setting, on the same (paired) trials.

Per cell: the true violation rate (the share of all the cell's cycles with some pair closer
than d_min, pooled over its trials, with a 95 % percentile-bootstrap interval over trials),
the smallest true separation of each trial (median and 1st percentile over trials), the
success rate (95 % CI) and the mean cycles to finish of the successful trials; before
(``separation="paper"``) and after (``"chance"``). Only trials run in both modes enter.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..summary import bootstrap_ci
from .base import success_rate

#: The study's modes in the table's order.
BEFORE, AFTER = "paper", "chance"


def paired_cells(rows: Sequence[dict]) -> dict[tuple, dict[str, list[dict]]]:
    """``(policy, K, source) -> {mode: trials}``, keeping the trials logged in both modes, in trial order."""
    by_key = {(r["policy"], r["robots"], r["source"], r["trial"], r["mode"]): r for r in rows}
    cells: dict[tuple, dict[str, list[dict]]] = {}
    for (p, k, src, t, mode), r in sorted(by_key.items(), key=lambda kv: kv[0][3]):
        if mode != BEFORE or (p, k, src, t, AFTER) not in by_key:
            continue
        cell = cells.setdefault((p, k, src), {BEFORE: [], AFTER: []})
        cell[BEFORE].append(r)
        cell[AFTER].append(by_key[(p, k, src, t, AFTER)])
    return cells


def violation_rate(trials: Sequence[dict]) -> tuple[float, float, float]:
    """(rate, low, high) in percent of the cycles with a true pair below d_min, pooled over the
    trials; the interval resamples trials."""
    v = np.array([r["violation_cycles"] for r in trials], dtype=float)
    c = np.array([max(r["cycles"], 1) for r in trials], dtype=float)
    lo, hi = bootstrap_ci(np.arange(len(v)), lambda i: v[i.astype(int)].sum() / c[i.astype(int)].sum())
    return 100 * v.sum() / c.sum(), 100 * lo, 100 * hi


def separation_stats(trials: Sequence[dict]) -> tuple[float, float]:
    """(median, 1st percentile) over trials of each trial's smallest true separation (m)."""
    m = np.array([r["min_separation"] for r in trials], dtype=float)
    m = m[np.isfinite(m)]
    if not m.size:
        return float("nan"), float("nan")
    return float(np.median(m)), float(np.percentile(m, 1))


def mean_cycles(trials: Sequence[dict]) -> float:
    """Mean cycles to finish of the successful trials (NaN without one)."""
    c = [r["cycles"] for r in trials if r["success"]]
    return float(np.mean(c)) if c else float("nan")


def _rate(x: tuple[float, float, float], digits: int = 1) -> str:
    return f"{x[0]:.{digits}f} [{x[1]:.{digits}f}, {x[2]:.{digits}f}]"


def table(rows: Sequence[dict]) -> str:
    """One markdown row per (policy, K, source): before -> after."""
    out = [
        "| policy | K | source | trials | cycles < d_min, % (95 % CI): paper | chance "
        "| smallest separation (m), median / 1st pct: paper | chance | success, % (95 % CI): paper | chance "
        "| cycles to finish: paper | chance |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (p, k, src), cell in sorted(paired_cells(rows).items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2])):
        b, a = cell[BEFORE], cell[AFTER]
        sb, sa = separation_stats(b), separation_stats(a)
        out.append(
            f"| {p} | {k} | {src} | {len(b)} | {_rate(violation_rate(b))} | {_rate(violation_rate(a))} "
            f"| {sb[0]:.2f} / {sb[1]:.2f} | {sa[0]:.2f} / {sa[1]:.2f} "
            f"| {_rate(success_rate(b), 0)} | {_rate(success_rate(a), 0)} "
            f"| {mean_cycles(b):.0f} | {mean_cycles(a):.0f} |"
        )
    return "\n".join(out) + "\n"


def goals(rows: Sequence[dict]) -> str:
    """Per (policy, K), both sources pooled: the issue's goal (violations <= 1 % of cycles,
    success within 1 point, cycles to finish within +10 % on the trials both modes finished)."""
    pooled: dict[tuple, dict[str, list[dict]]] = {}
    for (p, k, _), cell in paired_cells(rows).items():
        dst = pooled.setdefault((p, k), {BEFORE: [], AFTER: []})
        for mode in (BEFORE, AFTER):
            dst[mode] += cell[mode]
    out = [
        "| policy | K | trials | cycles < d_min, %: paper -> chance (95 % CI) | success, %: paper -> chance "
        "| cycles, both succeeded: paper -> chance | goal met |",
        "|---|---|---|---|---|---|---|",
    ]
    for (p, k), cell in sorted(pooled.items()):
        b, a = cell[BEFORE], cell[AFTER]
        vb, va = violation_rate(b), violation_rate(a)
        sb, sa = success_rate(b)[0], success_rate(a)[0]
        both = [(x["cycles"], y["cycles"]) for x, y in zip(b, a) if x["success"] and y["success"]]
        cb, ca = (np.mean([x for x, _ in both]), np.mean([y for _, y in both])) if both else (np.nan, np.nan)
        met = {
            "violations": va[0] <= 1.0,
            "success": sa >= sb - 1.0,
            "cycles": bool(ca <= 1.10 * cb) if both else False,
        }
        verdict = "yes" if all(met.values()) else "no: " + ", ".join(name for name, ok in met.items() if not ok)
        out.append(
            f"| {p} | {k} | {len(b)} | {vb[0]:.1f} -> {_rate(va)} | {sb:.0f} -> {sa:.0f} "
            f"| {cb:.0f} -> {ca:.0f} ({100 * (ca / cb - 1):+.0f} %) | {verdict} |"
        )
    return "\n".join(out) + "\n"


def figure(
    rows: Sequence[dict], path: Path, policies: Sequence[str] = ("mi", "learned"), ks: Sequence[int] = (4, 10)
) -> None:
    """True smallest separation against the cycle at K = 4 and 10: the median over trials and
    the smallest, paper's rule against the chance constraint; d_min dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = paired_cells([r for r in rows if "separation_series" in r])
    fig, axes = plt.subplots(len(ks), len(policies), figsize=(4.6 * len(policies), 3.2 * len(ks)), squeeze=False)
    for i, k in enumerate(ks):
        for j, p in enumerate(policies):
            ax = axes[i][j]
            trials: dict[str, list[dict]] = {mode: [] for mode in (BEFORE, AFTER)}
            for (pp, kk, _), cell in cells.items():
                if pp == p and kk == k:
                    for mode in (BEFORE, AFTER):
                        trials[mode] += cell[mode]
            for mode, colour in ((BEFORE, "tab:grey"), (AFTER, "tab:blue")):
                series = [r["separation_series"] for r in trials[mode]]
                if not series:
                    continue
                n = max(len(s) for s in series)
                arr = np.full((len(series), n), np.nan)
                for row, s in enumerate(series):
                    arr[row, : len(s)] = s
                live = np.sum(np.isfinite(arr), axis=0) >= max(1, len(series) // 2)  # half the trials still run
                x = np.arange(1, n + 1)[live]
                label = "paper's rule" if mode == BEFORE else "chance constraint"
                ax.plot(x, np.nanmedian(arr, axis=0)[live], color=colour, label=f"{label}: median")
                ax.plot(x, np.nanmin(arr, axis=0)[live], color=colour, lw=0.8, ls=":", label=f"{label}: smallest")
            ax.axhline(rows[0].get("d_min", 4.0) if rows else 4.0, color="tab:red", ls="--", lw=1, label="d_min")
            ax.set(title=f"{p}, K = {k} ({len(trials[BEFORE])} trials)", xlabel="cycle", ylabel="true separation (m)")
            ax.set_ylim(0, 12)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(rows: Sequence[dict]) -> str:
    """The study's table: the goals, then every cell."""
    return "## Goals per policy and K (both sources)\n\n" + goals(rows) + "\n## Every cell\n\n" + table(rows)
