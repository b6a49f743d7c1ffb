"""Image figures: SDpp, the example error images and the mean 2D power spectrum."""

from __future__ import annotations

import math

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from ..spectra import convention_of
from .layout import image_grid, show_image
from .style import FIGURE_WIDTHS, TIMES_SQRT_S, ZERO_NOTE, as_list, check_comparable, display_image, figure_width, log_axis, new_figure, styled, units

__all__ = ["plot_sdpp", "plot_sdpp_grid", "plot_errors", "plot_spectrum"]


def _sdpp_vmax(analyses: Sequence[Any], vmax: float | None) -> float:
    if vmax is not None:
        v = float(vmax)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"vmax must be a positive number; got {vmax!r}")
        return v
    tops = [float(np.quantile(display_image(a.sdpp_image, rms=True), 0.995)) for a in analyses]
    top = max(tops)
    return top if top > 0 else 1.0


def _centred_spectrum(analysis: Any) -> np.ndarray:
    p = np.asarray(analysis.power_image, dtype=float)
    return convention_of(analysis.options.get("convention")).display(p)


def _centred_extent(h: int, w: int) -> list[float]:
    """Edges in cycles per pixel of a DC-centred spectrum (DC at index n // 2)."""
    fx = (np.arange(w) - w // 2) / w
    fy = (np.arange(h) - h // 2) / h
    return [fx[0] - 0.5 / w, fx[-1] + 0.5 / w, fy[0] - 0.5 / h, fy[-1] + 0.5 / h]


@styled
def plot_sdpp(analysis: Any, *, ax: Any = None, vmax: float | None = None, cmap: str = "magma", colorbar: bool = True) -> Any:
    """The SDpp image (standard deviation per pixel against the reference) with a colour bar.

    Parameters
    ----------
    analysis
        One analysis. In RGB mode the channels are combined as
        ``sqrt(mean_c SDpp_c^2)``, the per-pixel root of the RGB MSE.
    ax
        Axes to draw into; default: a new figure.
    vmax
        Top of the colour scale (same units as ``e_n``); default: the 99.5th
        percentile, so a few outlier pixels do not wash out the image.
    cmap
        A matplotlib colour map name.
    colorbar
        Draw a colour bar.

    Returns
    -------
    matplotlib.figure.Figure
    """
    (a,) = as_list(analysis)[:1]
    top = _sdpp_vmax([a], vmax)
    grid = None
    if ax is None:
        grid = image_grid(new_figure(FIGURE_WIDTHS["column"] * 0.75, 2.0), 1, 1, a.height / a.width, colorbar=colorbar, cbar_shrink=0.9)
        ax = grid.axes[0][0]
    img = display_image(a.sdpp_image, rms=True)
    im = show_image(ax, img, rms=True, cmap=cmap, vmin=0.0, vmax=top)
    if grid is not None:
        grid.title(ax, f"SDpp: {a.name}")
    else:
        ax.set_title(f"SDpp: {a.name}")
    ax.set_axis_off()
    if colorbar:
        where = {"cax": grid.cax} if grid is not None else {"ax": ax, "shrink": 0.9}
        cb = ax.figure.colorbar(im, **where, extend="max" if img.max() > top else "neither")
        cb.ax.tick_params(labelsize=6)
        cb.set_label("SDpp" + (TIMES_SQRT_S if units(a) else ""))
    if grid is not None:
        grid.finish()
    return ax.figure


@styled
def plot_sdpp_grid(analyses: Any, *, vmax: float | None = None, cmap: str = "magma", width: str | float | None = None) -> Any:
    """SDpp images of several analyses side by side on one shared colour scale.

    Parameters
    ----------
    analyses
        One or more analyses.
    vmax
        Top of the shared colour scale; default: the largest 99.5th percentile.
    cmap
        A matplotlib colour map name.
    width
        ``"column"``, ``"double"`` (default for three or more) or inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    items = as_list(analyses)
    check_comparable(items, "images")  # one colour scale: raw and x sqrt(s) SDpp never share it
    top = _sdpp_vmax(items, vmax)
    n = len(items)
    w = figure_width(width, "column" if n <= 2 else "double")
    aspect = max(a.height / a.width for a in items)
    grid = image_grid(new_figure(w, 2.0), 1, n, aspect, cbar_shrink=0.9)
    axes = grid.axes[0]
    im = None
    clipped = False
    for ax, a in zip(axes, items):
        img = display_image(a.sdpp_image, rms=True)
        clipped |= bool(img.max() > top)
        im = show_image(ax, img, rms=True, cmap=cmap, vmin=0.0, vmax=top)
        grid.title(ax, a.name)
        ax.set_axis_off()
    cb = grid.fig.colorbar(im, cax=grid.cax, extend="max" if clipped else "neither")
    cb.ax.tick_params(labelsize=6)
    cb.set_label("SDpp" + (TIMES_SQRT_S if units(items[0]) else ""))
    grid.finish()
    return grid.fig


@styled
def plot_errors(analyses: Any, *, vmax: float | None = None, cmap: str = "RdBu_r", width: str | float | None = None) -> Any:
    """The error images of the lowest-, median- and highest-MSE renders.

    One row per analysis, three columns, all on one symmetric diverging scale
    (``-vmax`` blue, 0 white, ``+vmax`` red), so rows compare directly.

    Parameters
    ----------
    analyses
        One or more analyses holding ``examples`` (``analyze(..., examples=True)``).
    vmax
        Half-range of the scale; default: the 99.5th percentile of ``|e|``
        over all panels.
    cmap
        A diverging matplotlib colour map.
    width
        ``"column"``, ``"double"`` (default) or inches.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    InputError
        When an analysis holds no example error images.
    """
    items = as_list(analyses)
    keys = ("lowest", "median", "highest")
    for a in items:
        missing = [k for k in keys if k not in a.examples]
        if missing:
            raise InputError(f"{a.name!r} holds no {', '.join(missing)} error image(s); analyse with examples=True")
    check_comparable(items, "images")
    imgs = [[display_image(a.examples[k], rms=False) for k in keys] for a in items]
    if vmax is None:
        allv = np.concatenate([np.abs(x).ravel() for row in imgs for x in row])
        top = float(np.quantile(allv, 0.995)) or 1.0
    else:
        top = _sdpp_vmax(items, vmax)
    w = figure_width(width, "double")
    aspect = max(a.height / a.width for a in items)
    grid = image_grid(new_figure(w, 2.0), len(items), 3, aspect, cbar_shrink=0.9)
    axes = grid.axes
    im = None
    for r, (a, row) in enumerate(zip(items, imgs)):
        order = np.argsort(a.mse, kind="stable")
        picks = {"lowest": order[0], "median": order[len(order) // 2], "highest": order[-1]}
        for c, (k, img) in enumerate(zip(keys, row)):
            ax = axes[r][c]
            im = show_image(ax, img, cmap=cmap, vmin=-top, vmax=top)
            i = picks[k]
            name = f"{a.name}\n" if len(items) > 1 else ""  # its own line: shortened alone, the MSE line stays whole
            grid.title(ax, f"{name}{k} MSE {a.mse[i]:.3g}\n{a.files[i]}", fontsize=6.5)
            ax.set_axis_off()
    cb = grid.fig.colorbar(im, cax=grid.cax, extend="both")
    cb.ax.tick_params(labelsize=6)
    cb.set_label("error e\u2099" + (TIMES_SQRT_S if units(items[0]) else ""))
    grid.finish()
    return grid.fig


@styled
def plot_spectrum(analyses: Any, *, cmap: str = "viridis", width: str | float | None = None) -> Any:
    """The mean 2D error power spectrum, log colour scale, DC at the centre.

    Axes are frequencies in cycles per pixel. ``normalized`` spectra (DC at
    ``[0, 0]``) are ``fftshift``-ed for display; ``paper`` spectra are
    already centred. Several analyses share one colour scale.

    Parameters
    ----------
    analyses
        One or more analyses.
    cmap
        A matplotlib colour map name.
    width
        ``"column"`` (default for one), ``"double"`` (default for several) or inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import LogNorm, Normalize

    items = as_list(analyses)
    check_comparable(items)
    specs = [_centred_spectrum(a) for a in items]
    pos = np.concatenate([s[s > 0].ravel() for s in specs])
    zero = pos.size == 0
    norm = Normalize(0.0, 1.0) if zero else LogNorm(vmin=float(np.quantile(pos, 0.005)), vmax=float(pos.max()))
    n = len(items)
    w = figure_width(width, "column" if n == 1 else "double")
    grid = image_grid(new_figure(w, 2.0), 1, n, 1.0, labelled=True)  # both axes span one cycle per pixel
    axes = grid.axes[0]
    im = None
    for ax, a, s in zip(axes, items, specs):
        im = show_image(ax, s if zero else np.where(s > 0, s, np.nan), cmap=cmap, norm=norm, origin="lower", extent=_centred_extent(*s.shape))
        if zero:
            ax.text(0.5, 0.5, ZERO_NOTE, transform=ax.transAxes, ha="center", va="center", fontsize=6.5, color="w", wrap=True, gid="zero-note")
        grid.title(ax, a.name)
        ax.set_xlabel("fx (cycles/pixel)")
        ax.set_ylabel("fy (cycles/pixel)" if ax is axes[0] else "")
    cb = grid.fig.colorbar(im, cax=grid.cax)
    if not zero:
        log_axis(cb.ax.yaxis)
    cb.ax.tick_params(labelsize=6)
    cb.set_label("mean power" + (" (\u00d7 s)" if units(items[0]) else ""))
    grid.finish()
    return grid.fig
