"""Figures: library functions that take data and return a matplotlib Figure (Agg, no screen)."""

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def monte_carlo_figure(results):
    """Interval plot of position and attitude error per configuration (paper Figs. 14 and 15).

    ``results``: ConfigResult list. Boxes span the runs' quartiles, whiskers 5-95 %, the dot is
    the mean, the cross the paper's Table 4 value.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    names = [r.name for r in results]
    x = np.arange(len(results))
    for ax, attr, k, unit in (
        (axes[0], "e_s", 0, "position error e_s (m)"),
        (axes[1], "e_o", 1, "attitude error e_o (deg)"),
    ):
        data = [getattr(r, attr) for r in results]
        ax.boxplot(data, positions=x, whis=(5, 95), widths=0.5, showfliers=True)
        ax.plot(x, [d.mean() for d in data], "o", color="C0", label="arraycal mean")
        paper = [r.paper[k] if r.paper else np.nan for r in results]
        ax.plot(x, paper, "x", color="C3", ms=10, mew=2, label="paper Table 4")
        ax.set_xticks(x, names)
        ax.set_ylabel(unit)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend()
    n = len(results[0].e_s) if results else 0
    fig.suptitle(f"Monte Carlo errors per configuration ({n} runs each)")
    return fig


def save_figure(fig, path):
    """Save a figure as PNG atomically and close it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
        plt.close(fig)
