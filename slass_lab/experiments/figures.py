"""Matplotlib figures of the paper: Fig. 1 (trajectories) and Fig. 2 (RMSE and distance curves)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg", force=False)
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from policies.rollout import EpisodeRecord

START_MARKERS = ("^", "s", "*", "D", "v", "P", "X", "h")
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def _save(fig: Figure, path: Path) -> Path:
    """Write atomically through a temp file unique to this process: a half-written PNG never
    replaces a good one, and a failed write leaves no temp file."""
    from .storage import atomic_write

    FigureCanvasAgg(fig)
    return atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=120, bbox_inches="tight"))


def draw_trajectories(
    ax: Axes,
    true_positions: np.ndarray,
    source: np.ndarray,
    area: Sequence[float],
    *,
    estimated: np.ndarray | None = None,
    title: str = "",
) -> None:
    """Fig. 1 panel: true robot trajectories (T, K, 2), start markers, the source."""
    k = true_positions.shape[1]
    for r in range(k):
        col = COLORS[r % len(COLORS)]
        ax.plot(true_positions[:, r, 0], true_positions[:, r, 1], "-", color=col, lw=1.3, label=f"robot {r + 1}")
        if estimated is not None:
            ax.plot(estimated[:, r, 0], estimated[:, r, 1], ":", color=col, lw=0.9)
        ax.plot(*true_positions[0, r], marker=START_MARKERS[r % len(START_MARKERS)], color=col, ms=9, ls="")
    ax.plot(*source, marker="o", color="red", ms=8, ls="", label="source")
    x0, y0, x1, y1 = area
    pts = true_positions.reshape(-1, 2)
    ax.set_xlim(min(x0, pts[:, 0].min()) - 5, max(x1, pts[:, 0].max()) + 5)
    ax.set_ylim(min(y0, pts[:, 1].min()) - 5, max(y1, pts[:, 1].max()) + 5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(loc="lower right", fontsize=7)


def trajectory_figure(records: Sequence[EpisodeRecord], path: Path) -> Path:
    """Fig. 1: one panel per episode record (``policies.EpisodeRecord``)."""
    n = len(records)
    fig = Figure(figsize=(4.2 * n, 4.2))
    for i, rec in enumerate(records):
        ax = fig.add_subplot(1, n, i + 1)
        cfg = rec.config
        status = f"reached in {rec.cycles}" if rec.success else f"not reached ({rec.cycles})"
        draw_trajectories(
            ax,
            np.asarray(rec.true_positions),
            np.asarray(rec.source_position if rec.source_position is not None else cfg.source_position),
            cfg.area,
            estimated=np.asarray(rec.estimated_positions),
            title=f"{rec.policy['name']}, K={cfg.num_robots}, seed {rec.seed}: {status}",
        )
    return _save(fig, path)


def curves_figure(panels: list[dict], path: Path) -> Path:
    """Fig. 2: panels of curves. Each panel: ``{"title", "ylabel", "curves": {label: (n, y)}}``."""
    fig = Figure(figsize=(5.0 * min(len(panels), 2), 3.8 * ((len(panels) + 1) // 2)))
    cols = min(len(panels), 2)
    rows = (len(panels) + 1) // 2
    for i, panel in enumerate(panels):
        ax = fig.add_subplot(rows, cols, i + 1)
        for label, (x, y) in panel["curves"].items():
            ax.plot(x, y, label=label, lw=1.4)
        ax.set_xlabel("control cycle n")
        ax.set_ylabel(panel["ylabel"])
        ax.set_title(panel["title"], fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
