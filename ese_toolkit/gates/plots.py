"""Plots of the gates' results (matplotlib's object API, no pyplot state)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure", "plot_check", "plot_compare"]


def figure(width: float, height: float, *, layout: str | None = "constrained") -> Any:
    """A matplotlib ``Figure`` on an Agg canvas, not registered with pyplot (``layout=None``: fixed axes positions)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def plot_check(result: Any, path: Path) -> None:
    """Histogram of the raw p-values and a -log10 p map of a :class:`~ese_toolkit.gates.result.CheckResult`."""
    import matplotlib

    fig = figure(10, 4, layout=None)  # fixed positions: no layout passes at draw time
    ax1 = fig.add_axes((0.07, 0.12, 0.40, 0.78))
    ax2 = fig.add_axes((0.53, 0.05, 0.36, 0.85))
    cax = fig.add_axes((0.90, 0.15, 0.015, 0.65))
    p = result.p_map.ravel()
    p = p[np.isfinite(p)]  # untestable pixels are NaN
    bins = 40
    counts, edges = np.histogram(p, bins=bins, range=(0, 1))
    ax1.stairs(counts, edges, fill=True, color="#4477aa")
    ax1.axhline(p.size / bins, color="k", ls="--", lw=1, label="uniform (unbiased)")
    word = "tile" if (result.tile or 1) > 1 else "pixel"
    ax1.set_xlabel(f"per-{word} p-value (uncorrected)")
    ax1.set_ylabel("count")
    why = f"rejected by the {', '.join(result.rejected_by)}" if result.rejected_by else f"{result.failing} fail over all levels"
    ax1.set_title(f"{result.verdict}: {why}; {result.n_tests} {word}s tested here ({result.correction})", fontsize=9)
    ax1.legend(loc="upper right")
    with np.errstate(divide="ignore"):
        lp = -np.log10(np.maximum(result.p_map.min(axis=2), 1e-300))
    cmap = matplotlib.colormaps["magma"].with_extremes(bad="#bbbbbb")
    im = ax2.imshow(np.ma.masked_invalid(lp), cmap=cmap, interpolation="nearest")
    ax2.set_title("-log10 p (min over channels)" + (f", {result.tile}x{result.tile} tiles" if (result.tile or 1) > 1 else ", pixels") + "; grey: untested", fontsize=9)
    ax2.set_xticks([])
    ax2.set_yticks([])
    fig.colorbar(im, cax=cax)
    fig.savefig(path, dpi=100)


def plot_compare(result: Any, path: str | Path) -> None:
    """The figure of a :class:`~ese_toolkit.gates.compare.CompareResult`: per-render MSE of both sides and the band power ratios."""
    from .bands import FREQUENCY_RANGES

    fig = figure(11, 4)
    ax1, ax2 = fig.subplots(1, 2)
    data = [d for d in (result.baseline_mse, result.candidate_mse) if d is not None]
    if len(data) == 2:
        ax1.boxplot(data, showmeans=True)
        ax1.set_xticks([1, 2], ["baseline", "candidate"])
        ax1.set_yscale("log")
        ax1.set_ylabel("MSE per render" + (" x mean time" if result.equal_time else ""))
    ax1.set_title(f"{result.verdict}: ratio {result.ratio:.3g} [{result.low:.3g}, {result.high:.3g}]")
    b = result.bands
    labels = list(dict.fromkeys(b["band"]))
    x = np.arange(len(labels))
    for r, (name, color) in enumerate(zip(FREQUENCY_RANGES, ("#4477aa", "#228833", "#ee6677"))):
        sub = b[b["range"] == name].set_index("band").loc[labels]
        y = sub["ratio"].to_numpy(dtype=float)
        err = np.vstack([y - sub["low"].to_numpy(dtype=float), sub["high"].to_numpy(dtype=float) - y])
        ax2.errorbar(x + (r - 1) * 0.2, y, yerr=np.abs(err), fmt="o", color=color, label=f"{name} frequencies", capsize=3)
    ax2.axhline(1, color="k", lw=1, ls="--")
    ax2.set_yscale("log")
    ax2.set_xticks(x, labels)
    ax2.set_xlabel("ESE band (MSE percentiles)")
    ax2.set_ylabel("power ratio candidate / baseline")
    ax2.legend(fontsize=8)
    fig.savefig(path, dpi=100)
