"""What the beyond-the-paper sweeps report alike: a success rate with its 95 % interval,
and the figure of success and decision time against the team size K."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .summary import bootstrap_ci


def success_rate(cell: Sequence[dict]) -> tuple[float, float, float]:
    """``(rate, low, high)`` in percent: the trials' success rate and its percentile-bootstrap 95 % CI."""
    s = np.array([r["success"] for r in cell], dtype=float)
    lo, hi = bootstrap_ci(s, np.mean)
    return 100 * s.mean(), 100 * lo, 100 * hi


def success_text(cell: Sequence[dict]) -> str:
    """``"95 % | [85, 100] %"``: two table columns."""
    rate, lo, hi = success_rate(cell)
    return f"{rate:.0f} % | [{lo:.0f}, {hi:.0f}] %"


def success_and_time_figure(
    series: dict[str, list[tuple[int, list[dict]]]], time_key: str, time_title: str, path: Path
) -> None:
    """Two panels against K, one line per series (``label -> [(K, trials), ...]``): success
    with its CI, and the mean of ``time_key`` (ms)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    for label, cells in series.items():
        if not cells:
            continue
        ks = [k for k, _ in cells]
        rates = np.array([success_rate(cell) for _, cell in cells])
        a.errorbar(ks, rates[:, 0], yerr=[rates[:, 0] - rates[:, 1], rates[:, 2] - rates[:, 0]],
                   marker="o", capsize=3, label=label)  # fmt: skip
        b.plot(ks, [np.mean([r[time_key] for r in cell]) for _, cell in cells], marker="o", label=label)
    a.set(xlabel="robots K", ylabel="success (%)", ylim=(0, 105), title="MI: success (95 % CI)")
    b.set(xlabel="robots K", ylabel="ms", title=time_title)
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
