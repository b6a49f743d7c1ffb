"""Plots of the gates' results (matplotlib's object API, no pyplot state).

The ``-log10 p`` map of :func:`check_figure` has a fixed, documented colour
scale, so maps of different runs read alike and noise never looks like a
finding: it runs from 0 (p = 1) to ``-log10`` of the Bonferroni level of
the reported map, ``alpha_level / m`` (``alpha_level`` the level's share of
alpha, ``m`` its tested elements; the strictest per-element threshold of
every correction offered), where it saturates. The colour bar marks
``alpha`` (a dashed line: raw p below the gate's alpha) and the Bonferroni
level (the top). p = 0.19 is then 0.72 on a scale to, say, 5.6: dark, as it
should be; autoscaling made it bright yellow.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure", "plot_check", "plot_compare", "check_figure", "compare_figure", "p_map_scale"]


def figure(width: float, height: float, *, layout: str | None = "constrained") -> Any:
    """A matplotlib ``Figure`` on an Agg canvas, not registered with pyplot (``layout=None``: fixed axes positions)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def p_map_scale(result: Any) -> tuple[float, float, float]:
    """``(top, alpha line, Bonferroni level)`` of the ``-log10 p`` map: top ``= -log10(alpha_level / m)``, at least the alpha line.

    Examples
    --------
    >>> class R:
    ...     alpha, n_tests, tile, levels = 0.01, 1000, 1, ()
    >>> [round(x, 6) for x in p_map_scale(R())]
    [5.0, 2.0, 1e-05]
    """
    lv = next((x for x in getattr(result, "levels", ()) if x.tile == result.tile), None)
    share = float(lv.alpha) if lv is not None and lv.alpha > 0 else float(result.alpha)
    m = max(int(lv.n_tested if lv is not None and lv.n_tested else result.n_tests or 1), 1)
    level = share / m
    alpha_line = -math.log10(result.alpha)
    return max(-math.log10(level), alpha_line), alpha_line, level


def _wrapped(fig: Any, text: str, width_in: float, fontsize: float) -> str:
    from ..plots.layout import wrap_measured

    return wrap_measured(text, width_in, fontsize, fig)


def check_figure(result: Any) -> Any:
    """Histogram of the raw p-values and the ``-log10 p`` map (fixed scale, :func:`p_map_scale`) of a :class:`~ese_toolkit.gates.result.CheckResult`."""
    import matplotlib

    fig = figure(10, 4.2, layout=None)  # fixed positions: no layout passes at draw time
    ax1 = fig.add_axes((0.07, 0.13, 0.40, 0.66))
    ax2 = fig.add_axes((0.53, 0.05, 0.34, 0.74))
    cax = fig.add_axes((0.885, 0.12, 0.015, 0.6))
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
    ax1.set_title(_wrapped(fig, f"{result.verdict}: {why}; {result.n_tests} {word}s tested here ({result.correction})", 3.9, 9), fontsize=9)
    ax1.legend(loc="upper right")
    top, alpha_line, level = p_map_scale(result)
    with np.errstate(divide="ignore"):
        lp = -np.log10(np.maximum(result.p_map.min(axis=2), 1e-300))
    cmap = matplotlib.colormaps["magma"].with_extremes(bad="#bbbbbb")
    im = ax2.imshow(np.ma.masked_invalid(lp), cmap=cmap, interpolation="nearest", vmin=0.0, vmax=top)
    where = f"{result.tile}x{result.tile} tiles" if (result.tile or 1) > 1 else "pixels"
    ax2.set_title(_wrapped(fig, f"-log10 p (min over channels), {where}; grey: untested; scale 0 to the Bonferroni level {level:.2g}", 3.3, 9),
                  fontsize=9)
    ax2.set_xticks([])
    ax2.set_yticks([])
    cb = fig.colorbar(im, cax=cax, extend="max" if np.nanmax(np.where(np.isfinite(lp), lp, np.nan), initial=0.0) > top else "neither")
    cb.ax.axhline(alpha_line, color="#22bbee", ls="--", lw=1.2)
    nice = [t for t in cb.get_ticks() if 0 <= t <= top and abs(t - alpha_line) > 0.08 * top]
    cb.set_ticks(nice + [alpha_line], labels=[f"{t:g}" for t in nice] + [f"\u03b1 {result.alpha:g}"])
    cb.set_label(f"-log10 p (top: Bonferroni {level:.2g})", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    cb.ax.yaxis.set_label_coords(5.2, 0.5)
    return fig


def plot_check(result: Any, path: Path) -> None:
    """Write :func:`check_figure` to ``path`` (PNG, 100 dpi)."""
    check_figure(result).savefig(path, dpi=100)


def compare_figure(result: Any) -> Any:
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
    return fig


def plot_compare(result: Any, path: str | Path) -> None:
    """Write :func:`compare_figure` to ``path`` (PNG, 100 dpi)."""
    compare_figure(result).savefig(path, dpi=100)
