"""matplotlib figures of analyses (loaded lazily; the Agg backend, no display needed).

References
----------
.. [1] A. Celarek et al. Quantifying the Error of Light Transport Algorithms.
   CGF 38(4), EGSR 2019 (the ESE plot's style).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_ese", "plot_sdpp", "save_analysis_plots", "BAND_PAIRS"]

#: Filled areas of the ESE plot: outer, middle and inner percentile band pairs.
BAND_PAIRS = (("0-10", "90-100"), ("10-20", "80-90"), ("20-50", "50-80"))


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_ese(analyses: Sequence[Any], *, ax: Any = None, title: str | None = None) -> Any:
    """The ESE plot in the paper's style: linear frequency, log power, band pairs filled, mean thick."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 3.6), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, a in enumerate(analyses):
        c = colors[i % len(colors)]
        f = a.frequencies
        labels = set(a.ese["band"])
        for j, (lo, hi) in enumerate(BAND_PAIRS):
            if lo in labels and hi in labels:
                ax.fill_between(f, a.band(lo), a.band(hi), color=c, alpha=0.12 + 0.1 * j, linewidth=0)
        ax.plot(f, a.band("mean"), color=c, linewidth=2.2, label=f"{a.caption}")
    ax.set_yscale("log")
    ax.set_xlabel("frequency (cycles / pixel)")
    unit = "normalized" if analyses[0].options.get("convention") != "paper" else "paper"
    ax.set_ylabel(f"error power ({unit})")
    ax.set_xlim(0, max(float(a.frequencies.max()) for a in analyses))
    ns = ", ".join(f"N={a.n}" for a in analyses)
    ax.set_title(title or f"Error Spectrum Ensemble ({ns})", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    return ax.figure


def plot_sdpp(analysis: Any, *, ax: Any = None, vmax: float | None = None) -> Any:
    """The SDpp image with a colour bar."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(4, 3.4), constrained_layout=True)
    img = analysis.sdpp_image.mean(axis=2)
    im = ax.imshow(img, cmap="magma", vmin=0, vmax=vmax if vmax is not None else float(np.quantile(img, 0.99)) or None)
    ax.set_title(f"SDpp: {analysis.name}", fontsize=9)
    ax.set_axis_off()
    ax.figure.colorbar(im, ax=ax, shrink=0.85)
    return ax.figure


def save_analysis_plots(analysis: Any, out_dir: str | Path) -> list[Path]:
    """Write the standard figures of one analysis as PNG; returns the paths."""
    plt = _plt()
    out = Path(out_dir)
    paths = []
    for name, fig in (("ese.png", plot_ese([analysis])), ("sdpp.png", plot_sdpp(analysis))):
        p = out / name
        fig.savefig(p, dpi=150)
        plt.close(fig)
        paths.append(p)
    return paths
