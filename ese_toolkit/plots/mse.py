"""The sorted per-render MSE with E[MSE] and its interval."""

from __future__ import annotations

from typing import Any

import numpy as np

from .style import as_list, check_comparable, color_of, column_axes, log_or_note, place_legend, positive, styled

__all__ = ["plot_mse"]


@styled
def plot_mse(analyses: Any, *, ax: Any = None, width: str | float | None = None) -> Any:
    """Sorted per-render MSE, with ``E[MSE]`` and its confidence interval.

    The x axis is the renders' percentile rank (``100 (i + 1/2) / N``), so sets
    of different size compare; the ensemble borders are dotted verticals. A
    long right tail is the sign of outliers (fireflies) that dominate
    ``E[MSE]``.

    Parameters
    ----------
    analyses
        One or more analyses (same relative-error setting; the MSE is raw in
        every analysis, time-normalised or not).
    ax
        Axes to draw into; default: a new figure.
    width
        Figure width for a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    items = as_list(analyses)
    check_comparable(items, "mse")
    ax, own = column_axes(ax, width)
    for i, a in enumerate(items):
        c = color_of(i)
        m = np.sort(np.asarray(a.mse, dtype=float), kind="stable")
        x = 100.0 * (np.arange(m.size) + 0.5) / m.size
        e = a.expected_mse
        ax.plot(x, positive(m), color=c, marker="o", markersize=2, linewidth=0.8, label=f"{a.name} (MSE_n, N={a.n})", gid=f"mse:{a.name}")
        ax.axhspan(e.low, e.high, color=c, alpha=0.15, linewidth=0)
        ax.axhline(e.value, color=c, linestyle="--", linewidth=1.0, gid=f"expected:{a.name}",
                   label=f"E[MSE] = {e.value:.3g} [{e.low:.3g}, {e.high:.3g}]" + ("" if e.reliable else " (unreliable)"))
    for b in items[0].options.get("borders") or ():
        ax.axvline(float(b), color="0.6", linestyle=":", linewidth=0.6)
    log_or_note(ax, np.concatenate([np.asarray(a.mse, dtype=float) for a in items]))
    ax.set_xlim(0, 100)
    ax.set_xlabel("renders, sorted by MSE (percentile)")
    ax.set_ylabel(("relative " if items[0].options.get("relative") else "") + "MSE (raw)")
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    e0 = items[0].expected_mse
    place_legend(ax, own, title=f"dashed: E[MSE]; shaded: its {e0.confidence:.0%} interval\n({e0.method}); dotted: band borders")
    return ax.figure
