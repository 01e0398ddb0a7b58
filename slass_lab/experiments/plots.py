"""The sweep's figures from its trial rows: Fig. 1 (trajectories) and Fig. 2a-d (curves)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from slass_env.model.config import SLASSConfig

from .summary import mean_curve, rmse_curve


def _trajectory(rows: list[dict], k: int) -> np.ndarray:
    rows = sorted(rows, key=lambda r: r["cycle"])
    return np.array([[[r[f"x_{i}"], r[f"y_{i}"]] for i in range(k)] for r in rows])


def write_figures(cells: dict, out: Path, cycles: int) -> list[Path]:
    """Fig. 1 for the MI policy (trial 0, each K), Fig. 2a/c (MI over K), 2b/d (policies at K = 2).

    Where the grid lacks MI or K = 2, the first policy and the K with most policies stand in.
    """
    from .figures import _save, curves_figure, draw_trajectories

    if not cells:
        return []
    policies = sorted({p for p, _ in cells})
    main = "mi" if "mi" in policies else policies[0]
    ks = sorted(k for p, k in cells if p == main)
    by_k: dict = {}
    for p, k in cells:
        by_k.setdefault(k, []).append(p)
    k_cmp = 2 if len(by_k.get(2, [])) > 1 else max(by_k, key=lambda k: len(by_k[k]))
    n = np.arange(cycles + 1)
    paths = []

    fig = Figure(figsize=(4.2 * len(ks), 4.4))
    for i, k in enumerate(ks):
        trial0 = min(cells[(main, k)], key=lambda t: t[0]["trial"])
        last = trial0[-1]
        status = f"reached in {last['cycles_to_finish']}" if last["success"] else "not reached"
        cfg = SLASSConfig(num_robots=k)
        draw_trajectories(
            fig.add_subplot(1, len(ks), i + 1),
            _trajectory(trial0, k),
            np.array([trial0[0]["source_x"], trial0[0]["source_y"]]),
            cfg.area,
            title=f"Fig. 1: {main}, K={k} ({status})",
        )
    paths.append(_save(fig, out / "fig1_trajectories.png"))

    paths.append(
        curves_figure(
            [
                {
                    "title": f"Fig. 2a: RMSE of the source estimate, {main}",
                    "ylabel": "RMSE (m)",
                    "curves": {f"K={k}": (n, rmse_curve(cells[(main, k)], cycles)) for k in ks},
                }
            ],
            out / "fig2a_rmse_vs_K.png",
        )
    )
    paths.append(
        curves_figure(
            [
                {
                    "title": f"Fig. 2b: RMSE of the source estimate, K={k_cmp}",
                    "ylabel": "RMSE (m)",
                    "curves": {p: (n, rmse_curve(cells[(p, k_cmp)], cycles)) for p in sorted(by_k[k_cmp])},
                }
            ],
            out / "fig2b_rmse_vs_policy.png",
        )
    )
    paths.append(
        curves_figure(
            [
                {
                    "title": f"Fig. 2c: distance robot 1 - source, {main}",
                    "ylabel": "mean distance (m)",
                    "curves": {f"K={k}": (n, mean_curve(cells[(main, k)], "distance_0", cycles)) for k in ks},
                }
            ],
            out / "fig2c_distance_vs_K.png",
        )
    )
    paths.append(
        curves_figure(
            [
                {
                    "title": f"Fig. 2d: distance robot 1 - source, K={k_cmp}",
                    "ylabel": "mean distance (m)",
                    "curves": {
                        p: (n, mean_curve(cells[(p, k_cmp)], "distance_0", cycles)) for p in sorted(by_k[k_cmp])
                    },
                }
            ],
            out / "fig2d_distance_vs_policy.png",
        )
    )
    return paths
