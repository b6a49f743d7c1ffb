"""Figures of :class:`~ese_toolkit.rates.Convergence` results (matplotlib, imported lazily, no pyplot state).

Every function takes several results, so algorithms can be read off one
figure (on the time axis: equal-time comparisons), and an optional ``ax``.
They draw in the print style of :mod:`ese_toolkit.plots` (fonts, colours,
log axes labelled at 1, 2 and 5 x 10^k where a decade holds too few
labels). Names are never cut: the legend, below the panels, wraps them to
the figure width; panel titles are fixed short texts.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["plot_rates", "plot_band_rates", "plot_self_convergence", "plot_convergence_study", "save_convergence_plots", "KEYS"]

#: What the line styles of each panel mean (the legend title of a figure).
KEYS = {
    "rates": "E[MSE] vs budget: dots with intervals, solid: fit (band: beta interval), dashed: proxy from the smallest set, dotted: slope 1/b",
    "bands": "rate by frequency band: dotted at 1, the unbiased Monte Carlo rate",
    "self": "self-convergence: solid: fit b\u00b2 + v/k, dotted: 1/k, dashed: b\u00b2 floor (where its interval excludes 0)",
}


def _results(results: Any) -> list[Any]:
    items = [results] if hasattr(results, "beta") else list(results)
    if not items or not all(hasattr(r, "beta") and hasattr(r, "sets") for r in items):
        raise InputError("expected one or more Convergence results (from ese_toolkit.rates)")
    return items


def _name(r: Any, i: int) -> str:
    return r.label or f"set {i + 1}"


def _own_axes(ax: Any) -> tuple[Any, bool]:
    """``(ax, own)``: the caller's axes, or those of a new column-wide figure laid out with its legend below."""
    from ..plots.style import column_axes

    return column_axes(ax, "column")


def _finish(ax: Any, own: bool, key: str) -> None:
    """Lay out a figure made here: its legend (whole names, wrapped) and key below the axes."""
    if own:
        from ..plots.style import place_legend

        place_legend(ax, True, title=KEYS[key])


def _log_axes(ax: Any) -> None:
    from ..plots.style import log_axis

    ax.set_xscale("log")
    ax.set_yscale("log")
    log_axis(ax.xaxis)
    log_axis(ax.yaxis)


def _axis_label(axis: str) -> str:
    return {"spp": "samples per pixel", "time": "render time (s)"}.get(axis, "budget")


def _styled(func: Any) -> Any:
    from ..plots.style import styled

    return styled(func)


@_styled
def plot_rates(results: Any, *, ax: Any = None) -> Any:
    """E[MSE] against budget (log-log): interval bars, the fit with its beta band, the proxy's prediction from the smallest set, a 1/b slope."""
    from ..plots.style import color_of

    items = _results(results)
    ax, own = _own_axes(ax)
    for i, r in enumerate(items):
        c = color_of(i)
        b = r.budgets
        e = np.array([s.expected_mse for s in r.sets])
        lo, hi = np.array([s.low for s in r.sets]), np.array([s.high for s in r.sets])
        ax.errorbar(b, e, yerr=[e - lo, hi - e], fmt="o", ms=3, color=c, capsize=2,
                    label=f"{_name(r, i)}: beta {r.beta.value:.2f} [{r.beta.low:.2f}, {r.beta.high:.2f}]")
        bb = np.geomspace(b.min(), b.max(), 50)
        xc = float(np.mean(np.log(b)))
        yc = r.log_c - r.beta.value * xc
        lines = [np.exp(yc - beta * (np.log(bb) - xc)) for beta in (r.beta.low, r.beta.high)]
        ax.plot(bb, r.fitted(bb), "-", color=c, lw=1.0)
        ax.fill_between(bb, np.minimum(*lines), np.maximum(*lines), color=c, alpha=0.15, lw=0)
        s0 = r.sets[int(np.argmin(b))]
        ax.plot(bb, s0.expected_mse * s0.budget / bb, "--", color=c, lw=0.8, alpha=0.8)
    r0 = items[0]
    b0 = r0.budgets
    ax.plot(b0, 0.5 * r0.fitted(b0.min()) * b0.min() / b0, ":", color="0.4", lw=0.8)
    _log_axes(ax)
    ax.set(xlabel=_axis_label(r0.budget_axis), ylabel="E[MSE] (raw)")
    ax.set_title("E[MSE] vs budget")
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    _finish(ax, own, "rates")
    return ax.figure


@_styled
def plot_band_rates(results: Any, *, ax: Any = None) -> Any:
    """Beta per frequency band, with intervals, one series per result; the unbiased-MC rate 1 as a line."""
    from ..plots.style import color_of

    items = _results(results)
    ax, own = _own_axes(ax)
    names = [b.band for b in items[0].bands]
    x = np.arange(len(names) + 1)
    width = 0.8 / len(items)
    for i, r in enumerate(items):
        vals = [(r.beta.value, r.beta.low, r.beta.high)] + [(b.beta, b.low, b.high) for b in r.bands]
        v = np.array(vals)
        xs = x[: len(v)] - 0.4 + width * (i + 0.5)
        ax.errorbar(xs, v[:, 0], yerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]], fmt="o", ms=3, color=color_of(i), capsize=2, label=_name(r, i))
    ax.axhline(1.0, color="0.4", ls=":", lw=0.8)
    ax.set_xticks(x, ["all"] + names)
    ax.set(ylabel="beta (E[MSE] ~ b^-beta)", xlabel="frequency band")
    ax.set_title("rate by frequency band")
    ax.grid(True, axis="y", linewidth=0.3, alpha=0.5)
    _finish(ax, own, "bands")
    return ax.figure


@_styled
def plot_self_convergence(results: Any, *, ax: Any = None) -> Any:
    """E[MSE_k] of k-averages against k (log-log), the fit b^2 + v/k, and the b^2 floor with its interval where it excludes 0."""
    from ..plots.style import color_of

    items = [(i, r) for i, r in enumerate(_results(results)) if r.self_convergence is not None]
    ax, own = _own_axes(ax)
    ks_all: set[int] = set()
    for i, r in items:
        c = color_of(i)
        sc = r.self_convergence
        ks_all.update(int(k) for k in sc.ks)
        kk = np.geomspace(1, sc.ks[-1], 40)
        ax.plot(sc.ks, sc.mse, "o", ms=3, color=c, label=f"{_name(r, i)}: {sc.verdict}")
        ax.plot(kk, np.clip(sc.bias2.value + sc.v / kk, sc.mse.min() * 0.1, None), "-", color=c, lw=0.9)
        ax.plot(kk, sc.mse[0] / kk, ":", color=c, lw=0.8, alpha=0.7)
        if sc.levels_off:
            ax.axhspan(sc.bias2.low, sc.bias2.high, color=c, alpha=0.15, lw=0)
            ax.axhline(sc.bias2.value, color=c, ls="--", lw=0.8)
    ax.set(xlabel="renders averaged (k)", ylabel="E[MSE_k] (raw)")
    ax.set_title("self-convergence (largest set)")
    if items:
        _log_axes(ax)
        ks = sorted(ks_all)
        ax.set_xticks(ks, [str(k) for k in ks])
        ax.xaxis.set_minor_locator(_null_locator())
        ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    else:
        ax.text(0.5, 0.5, "no self-convergence (run without --no-self)", transform=ax.transAxes, ha="center", va="center", fontsize=6.5)
    _finish(ax, own, "self")
    return ax.figure


def _null_locator() -> Any:
    from matplotlib.ticker import NullLocator

    return NullLocator()


@_styled
def plot_convergence_study(results: Any, *, width: float = 7.0) -> Any:
    """The three panels side by side (``width`` inches): rates, band rates, self-convergence; one legend below, names whole."""
    from ..plots.layout import PAD, agg_renderer, decorations, wrap_measured
    from ..plots.style import new_figure

    items = _results(results)
    fig = new_figure(width, 3.0)
    axes = [fig.add_axes((0.0, 0.0, 1.0, 1.0)) for _ in range(3)]
    plot_rates(items, ax=axes[0])
    plot_band_rates(items, ax=axes[1])
    plot_self_convergence(items, ax=axes[2])
    handles = axes[0].get_legend_handles_labels()[0]
    labels = [f"{_name(r, i)}: beta {r.beta.value:.2f} [{r.beta.low:.2f}, {r.beta.high:.2f}]"
              + (f"; self-convergence: {r.self_convergence.verdict}" if r.self_convergence is not None else "") for i, r in enumerate(items)]
    fs = 6.5
    labels = [wrap_measured(lb, width - 2 * PAD - 4.4 * fs / 72.0, fs, fig) for lb in labels]
    title = wrap_measured("; ".join(KEYS.values()), width - 2 * PAD - 0.15, fs, fig)
    leg = fig.legend(handles, labels, loc="lower center", alignment="left", title=title, fontsize=fs, title_fontsize=fs, bbox_to_anchor=(0.5, 0.0))
    _place_panels(fig, axes, leg, agg_renderer(fig), decorations)
    return fig


def _place_panels(fig: Any, axes: Sequence[Any], leg: Any, renderer: Any, decorations: Any) -> None:
    """Three panels of equal size in one row, their decorations measured once; the legend below; the figure as tall as needed."""
    from ..plots.layout import GAP, PAD

    width = fig.get_figwidth()
    ph = 0.56 * width / 3.0 + 0.4
    fig.set_size_inches(width, ph + 2.0, forward=False)
    m = [decorations(ax, renderer) for ax in axes]
    left, right = [x.left for x in m], [x.right for x in m]
    top, bottom = max(x.top for x in m), max(x.bottom for x in m)
    pw = (width - 2 * PAD - sum(left) - sum(right) - 2 * 2 * GAP) / 3.0
    lh = leg.get_window_extent(renderer).height / fig.dpi
    height = PAD + top + ph + bottom + GAP + lh + PAD
    fig.set_size_inches(width, height, forward=False)
    x = PAD
    for ax, lo, hi in zip(axes, left, right):
        x += lo
        ax.set_position([x / width, (height - PAD - top - ph) / height, pw / width, ph / height])
        x += pw + hi + 2 * GAP
    leg.set_bbox_to_anchor((0.5, PAD / height), transform=fig.transFigure)


def save_convergence_plots(results: Sequence[Any], out_dir: str | PathLike) -> list[Path]:
    """Write ``convergence.png`` (three panels) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from ..plots import save_figure

    return [save_figure(plot_convergence_study(results), out / "convergence.png", dpi=150)]
