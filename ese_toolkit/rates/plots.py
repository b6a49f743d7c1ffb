"""Figures of :class:`~ese_toolkit.rates.Convergence` results (matplotlib, imported lazily, no pyplot state).

Every function takes several results, so algorithms can be read off one
figure (on the time axis: equal-time comparisons), and an optional ``ax``.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["plot_rates", "plot_band_rates", "plot_self_convergence", "plot_convergence_study", "save_convergence_plots"]

_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def _results(results: Any) -> list[Any]:
    items = [results] if hasattr(results, "beta") else list(results)
    if not items or not all(hasattr(r, "beta") and hasattr(r, "sets") for r in items):
        raise InputError("expected one or more Convergence results (from ese_toolkit.rates)")
    return items


def _axes(ax: Any, width: float = 5.0, height: float = 3.8) -> tuple[Any, Any]:
    if ax is not None:
        return ax.figure, ax
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    return fig, fig.add_subplot()


def _axis_label(axis: str) -> str:
    return {"spp": "samples per pixel", "time": "render time (s)"}.get(axis, "budget")


def plot_rates(results: Any, *, ax: Any = None) -> Any:
    """E[MSE] against budget (log-log): interval bars, the fit with its beta band, the proxy's prediction from the smallest set, a 1/b slope."""
    items = _results(results)
    fig, ax = _axes(ax)
    for i, r in enumerate(items):
        c = _COLORS[i % len(_COLORS)]
        b = r.budgets
        e = np.array([s.expected_mse for s in r.sets])
        lo, hi = np.array([s.low for s in r.sets]), np.array([s.high for s in r.sets])
        name = r.label or f"set {i + 1}"
        ax.errorbar(b, e, yerr=[e - lo, hi - e], fmt="o", ms=4, color=c, capsize=3, label=f"{name}: beta {r.beta.value:.2f} [{r.beta.low:.2f}, {r.beta.high:.2f}]")
        bb = np.geomspace(b.min(), b.max(), 50)
        xc = float(np.mean(np.log(b)))
        yc = r.log_c - r.beta.value * xc
        lines = [np.exp(yc - beta * (np.log(bb) - xc)) for beta in (r.beta.low, r.beta.high)]
        ax.plot(bb, r.fitted(bb), "-", color=c, lw=1.2)
        ax.fill_between(bb, np.minimum(*lines), np.maximum(*lines), color=c, alpha=0.15, lw=0)
        s0 = r.sets[int(np.argmin(b))]
        ax.plot(bb, s0.expected_mse * s0.budget / bb, "--", color=c, lw=1, alpha=0.8)
    r0 = items[0]
    b0 = r0.budgets
    ax.plot(b0, 0.5 * r0.fitted(b0.min()) * b0.min() / b0, ":", color="0.4", lw=1)
    ax.set(xscale="log", yscale="log", xlabel=_axis_label(r0.budget_axis), ylabel="E[MSE]")
    ax.set_title("E[MSE] vs budget", fontsize="medium")
    ax.text(0.02, 0.02, "solid: fit (band: beta interval)\ndashed: proxy from smallest set\ndotted: slope 1/b", transform=ax.transAxes, fontsize="x-small", va="bottom", color="0.3")
    ax.legend(loc="upper right", fontsize="x-small")
    return fig


def plot_band_rates(results: Any, *, ax: Any = None) -> Any:
    """Beta per frequency band, with intervals, one series per result; the unbiased-MC rate 1 as a line."""
    items = _results(results)
    fig, ax = _axes(ax)
    names = [b.band for b in items[0].bands]
    x = np.arange(len(names) + 1)
    width = 0.8 / len(items)
    for i, r in enumerate(items):
        vals = [(r.beta.value, r.beta.low, r.beta.high)] + [(b.beta, b.low, b.high) for b in r.bands]
        v = np.array(vals)
        xs = x[: len(v)] - 0.4 + width * (i + 0.5)
        ax.errorbar(xs, v[:, 0], yerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]], fmt="o", color=_COLORS[i % len(_COLORS)], capsize=3, label=r.label or f"set {i + 1}")
    ax.axhline(1.0, color="0.4", ls=":", lw=1)
    ax.set_xticks(x, ["all"] + names)
    ax.set(ylabel="beta (E[MSE] ~ b^-beta)")
    ax.set_title("rate by frequency band (1: unbiased MC)", fontsize="medium")
    ax.legend(loc="best", fontsize="x-small")
    return fig


def plot_self_convergence(results: Any, *, ax: Any = None) -> Any:
    """E[MSE_k] of k-averages against k (log-log), the fit b^2 + v/k, and the b^2 floor with its interval where it excludes 0."""
    items = [(i, r) for i, r in enumerate(_results(results)) if r.self_convergence is not None]
    fig, ax = _axes(ax)
    ks_all: set[int] = set()
    for i, r in items:
        c = _COLORS[i % len(_COLORS)]
        sc = r.self_convergence
        ks_all.update(int(k) for k in sc.ks)
        kk = np.geomspace(1, sc.ks[-1], 40)
        ax.plot(sc.ks, sc.mse, "o", ms=4, color=c, label=f"{r.label or f'set {i + 1}'}: {sc.verdict}")
        ax.plot(kk, np.clip(sc.bias2.value + sc.v / kk, sc.mse.min() * 0.1, None), "-", color=c, lw=1)
        ax.plot(kk, sc.mse[0] / kk, ":", color=c, lw=1, alpha=0.7)
        if sc.levels_off:
            ax.axhspan(sc.bias2.low, sc.bias2.high, color=c, alpha=0.15, lw=0)
            ax.axhline(sc.bias2.value, color=c, ls="--", lw=1)
    ax.set(xscale="log", yscale="log", xlabel="renders averaged (k)", ylabel="E[MSE_k]")
    ax.set_title("self-convergence (largest set)", fontsize="medium")
    if items:
        ks = sorted(ks_all)
        ax.set_xticks(ks, [str(k) for k in ks])
        ax.minorticks_off()
        ax.text(0.02, 0.02, "solid: fit b^2 + v/k; dotted: 1/k\ndashed: b^2 floor (where it excludes 0)", transform=ax.transAxes, fontsize="x-small", va="bottom", color="0.3")
        ax.legend(loc="upper right", fontsize="x-small")
    return fig


def plot_convergence_study(results: Any, *, width: float = 14.0) -> Any:
    """The three panels side by side (``width`` inches): rates, band rates, self-convergence."""
    _axes(None)
    from matplotlib.figure import Figure

    items = _results(results)
    fig = Figure(figsize=(width, width * 0.31), layout="constrained")
    axes = fig.subplots(1, 3)
    plot_rates(items, ax=axes[0])
    plot_band_rates(items, ax=axes[1])
    plot_self_convergence(items, ax=axes[2])
    return fig


def save_convergence_plots(results: Sequence[Any], out_dir: str | PathLike) -> list[Path]:
    """Write ``convergence.png`` (three panels) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from ..plots import save_figure

    return [save_figure(plot_convergence_study(results), out / "convergence.png", dpi=110)]
