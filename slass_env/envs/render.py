"""Matplotlib rendering of an episode: ``rgb_array`` frames and a ``human`` window.

Headless-safe: ``rgb_array`` uses an off-screen Agg canvas and never imports pyplot; the
``human`` mode opens a pyplot window at its first render where a display exists, and where
none does (a non-interactive matplotlib backend) it warns once per process and draws
off-screen.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from ..belief.decentralised import DecentralisedBelief

_WARNED_NO_DISPLAY = False

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
MAX_SOURCE_POINTS = 3000


class Renderer:
    """Draws the true source, the robots and their trails, the source particles, the estimates."""

    def __init__(self, render_mode: str, fps: int = 10, size_px: int = 480) -> None:
        self.render_mode = render_mode
        self.fps = fps
        self.size_px = size_px
        self.fig: Any = None  # a matplotlib Figure, made on the first draw
        self._plt: Any = None  # matplotlib.pyplot in human mode

    def _figure(self) -> Any:
        if self.fig is not None:
            return self.fig
        dpi = 80
        inches = self.size_px / dpi
        if self.render_mode == "human":
            import matplotlib.pyplot as plt

            self._plt = plt
            self.fig = plt.figure(figsize=(inches, inches), dpi=dpi)
            _warn_once_without_display(plt)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(inches, inches), dpi=dpi)
            FigureCanvasAgg(self.fig)
        return self.fig

    def draw(self, core: Any) -> np.ndarray | None:
        fig = self._figure()
        fig.clear()
        ax = fig.add_subplot(1, 1, 1)
        cfg, world, belief = core.config, core.world, core.belief
        x0, y0, x1, y1 = cfg.area
        ax.add_patch(_rectangle(x0, y0, x1 - x0, y1 - y0))
        if isinstance(belief, DecentralisedBelief):  # every robot's own source particles
            sp = np.concatenate([belief.robot_belief(k).source_particles.reshape(-1, 2) for k in range(cfg.num_robots)])
        else:
            sp = belief.source_particles.reshape(-1, 2)
        if sp.shape[0] > MAX_SOURCE_POINTS:
            sp = sp[:: int(np.ceil(sp.shape[0] / MAX_SOURCE_POINTS))]
        ax.scatter(sp[:, 0], sp[:, 1], s=1, c="0.6", alpha=0.4, label="source particles")
        trails = np.asarray(core.trails)  # (T, K, 2)
        r_mean, _ = belief.robot_estimate()
        for k in range(cfg.num_robots):
            col = COLORS[k % len(COLORS)]
            ax.plot(trails[:, k, 0], trails[:, k, 1], "-", color=col, lw=1.2)
            ax.plot(*trails[0, k], marker="^", color=col, ms=7, ls="")
            ax.plot(*world.robot_positions[k], marker="o", color=col, ms=6, ls="")
            ax.plot(*r_mean[k], marker="o", mfc="none", mec=col, ms=10, ls="")
        s_mean, _ = belief.source_estimate()
        ax.plot(*world.source_position, marker="*", color="k", ms=14, ls="", label="source")
        ax.plot(*s_mean, marker="x", color="crimson", ms=10, mew=2, ls="", label="source estimate")
        pad = 0.1 * max(x1 - x0, y1 - y0)
        ax.set_xlim(x0 - pad, x1 + pad)
        ax.set_ylim(y0 - pad, y1 + pad)
        ax.set_aspect("equal")
        ax.set_title(f"SLASS K={cfg.num_robots}  cycle {world.cycle}", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
        fig.canvas.draw()
        if self.render_mode == "rgb_array":
            return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        if self._plt is not None and _interactive(self._plt):
            self._plt.pause(1.0 / self.fps)
        return None

    def close(self) -> None:
        if self.fig is not None and self._plt is not None:
            self._plt.close(self.fig)
        self.fig = None


def _rectangle(x: float, y: float, w: float, h: float) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, fill=False, ls="--", lw=0.8, ec="0.4")


def _warn_once_without_display(plt: Any) -> None:
    global _WARNED_NO_DISPLAY
    if not _interactive(plt) and not _WARNED_NO_DISPLAY:
        _WARNED_NO_DISPLAY = True
        import matplotlib

        warnings.warn(
            f"render_mode='human': matplotlib backend {matplotlib.get_backend()!r} cannot open a window "
            "(no display); frames are drawn off-screen. Use render_mode='rgb_array', or run where a "
            "display exists (e.g. MPLBACKEND=TkAgg).",
            stacklevel=4,
        )


def _interactive(plt: Any) -> bool:
    import matplotlib

    backend = matplotlib.get_backend().lower()
    return backend not in {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"} and "inline" not in backend
