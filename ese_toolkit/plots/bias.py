"""The bias panel and the thumbnails: where the mean render is off, how much of E[MSE] is bias, and what was rendered.

- :func:`plot_bias`: per analysis the mean error image ``X̄ - R`` on one
  symmetric diverging scale (blue below the reference, red above), and
  below it one bar per analysis splitting ``E[MSE]`` into ``bias²`` (dark,
  with its interval) and ``variance`` (light) (:mod:`ese_toolkit.analysis.bias`).
  A clamped or otherwise biased set shows a dark share and a coloured mean
  error image; an unbiased one shows noise around white and a share near 0.
- :func:`plot_thumbnails`: the reference and the mean render of each
  analysis, tone-mapped alike (one exposure, sRGB), so a wrong scene, a
  wrong camera or a black render is seen at a glance.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .layout import GAP, PAD, ellipsize, image_grid, panel_image, show_image, text_width, wrap_measured
from .style import FIGURE_WIDTHS, as_list, check_comparable, color_of, display_image, figure_width, new_figure, styled

__all__ = ["plot_bias", "plot_thumbnails", "reference_image", "tone_map"]

_LUMA = np.array([0.212671, 0.715160, 0.072169])
#: Font size of the split texts, their line height (inches), the bar's height and the room below the bars for the x axis (inches).
_FS = 6.0
_LINE = _FS * 1.15 / 72.0
_BAR = 0.12
_BOTTOM = 0.42


def _extend_below(fig: Any, extra: float) -> float:
    """Make ``fig`` ``extra`` inches taller, keeping every axes where it is in inches from the top; returns the new height."""
    h = fig.get_figheight()
    boxes = [(ax, ax.get_position()) for ax in fig.axes]
    new = h + extra
    fig.set_size_inches(fig.get_figwidth(), new, forward=False)
    for ax, p in boxes:
        ax.set_position([p.x0, (p.y0 * h + extra) / new, p.width, p.height * h / new])
    return new


def _split_texts(fig: Any, items: list[Any], width: float) -> list[str]:
    """Each analysis's line(s) above its bar: the name (shortened with an ellipsis if need be) and the numbers, whole."""
    out = []
    for a in items:
        b2, var = a.bias_variance
        e = a.expected_mse.value
        if not (e > 0 and math.isfinite(e)):
            out.append(ellipsize(a.name, width, _FS, fig) + "\nE[MSE] = 0: nothing to split")
            continue
        nums = (f"bias\u00b2 {b2.value:.3g} [{b2.low:.3g}, {b2.high:.3g}] + variance {var:.3g} = E[MSE] {e:.3g}"
                f" (bias\u00b2 {100 * b2.value / e:.1f}%)")
        one = f"{a.name}: {nums}"
        out.append(one if text_width(one, _FS, fig) <= width else ellipsize(a.name, width, _FS, fig) + "\n" + wrap_measured(nums, width, _FS, fig))
    return out


def _rows(texts: list[str]) -> list[float]:
    """Height (inches) of each analysis's row: its text lines, the bar, a gap."""
    return [t.count("\n") * _LINE + _LINE + _BAR + 0.07 for t in texts]


def _split_bars(fig: Any, items: list[Any], texts: list[str], height: float, side: float) -> Any:
    """The bar axes at the bottom of ``fig`` (``height`` inches): each analysis's E[MSE] as bias² (dark) + variance (light).

    The axes' y unit is the inch, so rows keep their size whatever the figure's.
    """
    w, fh = fig.get_figwidth(), fig.get_figheight()
    rows = _rows(texts)
    ax = fig.add_axes([side / w, (PAD + _BOTTOM) / fh, (w - 2 * side) / w, sum(rows) / fh])
    top = sum(rows)
    for i, (a, text, row) in enumerate(zip(items, texts, rows)):
        y = top - row + 0.035 + _BAR / 2  # the bar's centre, at the foot of its row
        top -= row
        b2, _ = a.bias_variance
        e = a.expected_mse.value
        c = color_of(i)
        ax.text(0.0, y + _BAR / 2 + 0.02, text, fontsize=_FS, va="bottom", linespacing=1.15, gid=f"split-text:{a.name}")
        if not (e > 0 and math.isfinite(e)):
            continue
        share = max(b2.value, 0.0) / e
        ax.barh(y, share, height=_BAR, color=c, alpha=0.9, linewidth=0, gid=f"bias2:{a.name}")
        ax.barh(y, 1.0 - share, left=share, height=_BAR, color=c, alpha=0.3, linewidth=0, gid=f"variance:{a.name}")
        if math.isfinite(b2.low) and math.isfinite(b2.high):
            lo, hi = min(max(b2.low / e, 0.0), 1.0), min(max(b2.high / e, 0.0), 1.0)
            ax.plot([lo, hi], [y, y], color="k", linewidth=0.8, gid=f"bias2-interval:{a.name}")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, sum(rows))
    ax.set_yticks([])
    ax.set_xticks([0, 0.25, 0.5, 0.75, 1.0], ["0", "25%", "50%", "75%", "100%"])
    ax.tick_params(axis="x", labelsize=6)
    ax.set_xlabel(wrap_measured("share of E[MSE]: bias\u00b2 (dark, black: its interval) + variance (light)", w - 2 * side, 6.5, fig),
                  fontsize=6.5, labelpad=1)
    for edge in ("left", "right", "top"):
        ax.spines[edge].set_visible(False)
    return ax


@styled
def plot_bias(analyses: Any, *, vmax: float | None = None, cmap: str = "RdBu_r", width: str | float | None = None) -> Any:
    """The bias panel: mean error images on one symmetric scale, and the bias² / variance split of each E[MSE].

    Parameters
    ----------
    analyses
        One or more analyses (their error images share a colour scale, so
        they must share the relative-error setting).
    vmax
        Half-range of the colour scale; default: the 99.5th percentile of
        ``|X̄ - R|`` over all panels.
    cmap
        A diverging matplotlib colour map.
    width
        ``"column"`` (default for one or two), ``"double"`` or inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import Normalize

    items = as_list(analyses)
    check_comparable(items, "mse")
    n = len(items)
    w = figure_width(width, "column" if n <= 2 else "double")
    imgs = [display_image(a.mean_error_image, rms=False) if np.size(a.mean_error_image) else None for a in items]
    known = [np.abs(x[np.isfinite(x)]).ravel() for x in imgs if x is not None]
    top = float(vmax) if vmax is not None else (float(np.quantile(np.concatenate(known), 0.995)) if known and np.concatenate(known).size else 0.0)
    top = top if top > 0 and math.isfinite(top) else 1.0
    aspect = max(a.height / a.width for a in items)
    grid = image_grid(new_figure(w, 2.0), 1, n, aspect, cbar_shrink=0.9)
    im = None
    for ax, a, img in zip(grid.axes[0], items, imgs):
        ax.set_axis_off()
        grid.title(ax, a.name)
        if img is None:
            ax.text(0.5, 0.5, "mean error not saved\n(analysed by an older version)", transform=ax.transAxes, ha="center", va="center", fontsize=6)
            continue
        im = show_image(ax, img, cmap=cmap, vmin=-top, vmax=top, gid=f"mean-error:{a.name}")
    if im is None:
        im = grid.axes[0][0].imshow(np.zeros((1, 1)), cmap=cmap, norm=Normalize(-top, top), visible=False)
    cb = grid.fig.colorbar(im, cax=grid.cax, extend="both")
    cb.ax.tick_params(labelsize=6)
    cb.set_label("mean error X\u0304 \u2212 R (raw)", fontsize=6.5)
    grid.finish()
    side = PAD + 0.12  # room for the half-width of the end tick labels (0, 100%)
    texts = _split_texts(grid.fig, items, w - 2 * side - 0.02)
    _extend_below(grid.fig, _BOTTOM + sum(_rows(texts)) + PAD + GAP)
    _split_bars(grid.fig, items, texts, grid.fig.get_figheight(), side)
    return grid.fig


def reference_image(analysis: Any) -> tuple[np.ndarray | None, str]:
    """``(reference pixels or None, what they are)`` for the thumbnails.

    The reference file named in the analysis's options when it is still
    there; else, for an absolute-error analysis, its luminance rebuilt as
    ``Y(mean render) - mean error`` (exact: both are linear); else ``None``.
    """
    ref = analysis.options.get("reference")
    if ref not in (None, "", "array", "mean of the renders") and Path(str(ref)).is_file():
        from ..io import read_image

        try:
            return np.asarray(read_image(ref).pixels, dtype=np.float64), f"reference\n{Path(str(ref)).name}"
        except Exception:  # a file that cannot be read any more: rebuilt below
            pass
    if ref == "mean of the renders":
        return None, "reference: the mean of the renders"
    if not analysis.options.get("relative") and np.size(analysis.mean_error_image):
        mean = np.asarray(analysis.mean_image, dtype=np.float64)
        y = mean[..., :3] @ _LUMA if mean.ndim == 3 and mean.shape[2] >= 3 else display_image(mean, rms=False)
        err = display_image(analysis.mean_error_image, rms=False)
        if err.shape == y.shape:
            return y - err, "reference\n(luminance, rebuilt)"
    return None, "reference: not available"


def tone_map(img: np.ndarray, exposure: float) -> np.ndarray:
    """Linear pixels times ``exposure``, clipped to [0, 1], sRGB-encoded (IEC 61966-2-1); RGB or grey."""
    a = np.asarray(img, dtype=np.float64)
    if a.ndim == 3:
        a = a[..., :3] if a.shape[2] >= 3 else a[..., 0]
    x = np.clip(np.nan_to_num(a * exposure), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _exposure(images: list[np.ndarray]) -> float:
    """One exposure for all thumbnails: the 99th percentile of their luminance maps to 1."""
    vals = []
    for img in images:
        a = np.asarray(img, dtype=np.float64)
        y = a[..., :3] @ _LUMA if a.ndim == 3 and a.shape[2] >= 3 else (a[..., 0] if a.ndim == 3 else a)
        vals.append(y[np.isfinite(y)].ravel())
    v = np.concatenate(vals) if vals else np.zeros(0)
    top = float(np.quantile(v, 0.99)) if v.size else 0.0
    return 1.0 / top if top > 0 else 1.0


@styled
def plot_thumbnails(analyses: Any, *, width: str | float | None = None) -> Any:
    """The reference and the mean render of each analysis, side by side, one exposure (sRGB).

    Parameters
    ----------
    analyses
        One or more analyses; the reference is drawn once when they share it.
    width
        ``"column"`` (default for up to two panels), ``"double"`` or inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    items = as_list(analyses)
    refs: dict[str, tuple[np.ndarray | None, str]] = {}
    for a in items:  # one panel per distinct reference (by its pixel digest where known, else its path)
        key = str(a.options.get("reference_digest") or a.options.get("reference"))
        if key not in refs:
            refs[key] = reference_image(a)
    panels = [(img, what) for img, what in refs.values() if img is not None]
    panels += [(np.asarray(a.mean_image, dtype=np.float64), f"mean of {a.n} renders\n{a.name}") for a in items]
    n = len(panels)
    w = figure_width(width, "column" if n <= 2 else "double") if width is not None or n > 2 else min(FIGURE_WIDTHS["column"], 1.75 * n)
    aspect = max(a.height / a.width for a in items)
    grid = image_grid(new_figure(w, 2.0), 1, n, aspect, colorbar=False)
    panels = [(panel_image(img, ax)[0], what) for ax, (img, what) in zip(grid.axes[0], panels)]  # linear pixels averaged, then tone-mapped
    exposure = _exposure([p for p, _ in panels])
    for ax, (img, what) in zip(grid.axes[0], panels):
        ax.imshow(tone_map(img, exposure), cmap="gray", vmin=0.0, vmax=1.0, interpolation="antialiased", gid=f"thumb:{what}")
        grid.title(ax, what, fontsize=6.5)
        ax.set_axis_off()
    grid.finish()
    return grid.fig
