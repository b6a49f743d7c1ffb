"""Shared style and helpers of the figures: sizes, colours, fonts, legends, log axes.

Every figure module of :mod:`ese_toolkit.plots` draws with these, so the
figures look alike and zero error draws a note instead of failing.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._validate import check_choice
from ..errors import InputError

__all__ = [
    "BAND_PAIRS", "FIGURE_WIDTHS", "FIGURE_FORMATS", "BUDGETS", "COLORS", "STYLE", "ZERO_NOTE",
    "styled", "figure_width", "plot_height", "new_figure", "as_list", "place_legend", "color_of",
    "check_comparable", "positive", "log_or_note", "units", "power_label", "display_image",
]

#: Filled areas of the ESE plot with the default borders: outer, middle and inner band pairs.
BAND_PAIRS = (("0-10", "90-100"), ("10-20", "80-90"), ("20-50", "50-80"))

#: Figure widths in inches: one column and the full text width of a two-column paper.
FIGURE_WIDTHS = {"column": 3.4, "double": 7.0}

#: File formats :func:`save_figure` writes, by suffix.
FIGURE_FORMATS = ("pdf", "svg", "png")

#: Budget axes of :func:`plot_convergence`.
BUDGETS = {
    "samples": "samples per pixel",
    "seconds": "render time (s)",
    "renders": "budget (multiples of one short render)",
    "auto": "seconds when every render's time is known, else samples, else renders",
}

COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442")
STYLE = {
    "font.size": 7.5,
    "axes.titlesize": 7.5,
    "axes.labelsize": 7.5,
    "legend.fontsize": 6.5,
    "legend.title_fontsize": 6.5,
    "xtick.labelsize": 6.5,
    "ytick.labelsize": 6.5,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.minor.width": 0.4,
    "ytick.minor.width": 0.4,
    "lines.linewidth": 1.0,
    "legend.frameon": False,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.hashsalt": "ese-toolkit",
    "image.interpolation": "nearest",
}


def styled(func: Callable[..., Any]) -> Callable[..., Any]:
    """Build the figure under the toolkit's print style (fonts are fixed at creation)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        import matplotlib

        with matplotlib.rc_context(STYLE):
            return func(*args, **kwargs)

    return wrapper


def figure_width(width: str | float | None, default: str) -> float:
    w = default if width is None else width
    if isinstance(w, str):
        check_choice("width", w, FIGURE_WIDTHS)
        return FIGURE_WIDTHS[w]
    try:
        v = float(w)
    except (TypeError, ValueError):
        raise InputError(f"width must be 'column', 'double' or inches > 0; got {width!r}") from None
    if not (math.isfinite(v) and 0.5 <= v <= 40):
        raise InputError(f"width must be 'column', 'double' or inches in [0.5, 40]; got {width!r}")
    return v


def plot_height(width: float, n_legend: int) -> float:
    """Height of a single-axes plot with its legend below: the axes stay wider than tall."""
    return 0.6 * min(width, 4.6) + 0.45 + 0.13 * n_legend


def new_figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def as_list(analyses: Any) -> list[Any]:
    """One analysis or a sequence of them, as a non-empty list."""
    items = [analyses] if hasattr(analyses, "ese") else list(analyses)
    if not items:
        raise InputError("expected at least one analysis; got none")
    for a in items:
        if not hasattr(a, "ese") or not hasattr(a, "expected_mse"):
            raise InputError(f"expected Analysis results (from ese_toolkit.analyze or load); got {type(a).__name__}")
    return items


def place_legend(ax: Any, own: bool, **kw: Any) -> None:
    """Below the axes for a figure made here (never hides data), else inside at the best place."""
    if own:
        ax.figure.legend(handles=ax.get_legend_handles_labels()[0], loc="outside lower center", alignment="left", **kw)
    else:
        ax.legend(loc="best", alignment="left", **kw)


def color_of(i: int) -> str:
    return COLORS[i % len(COLORS)]


def check_comparable(analyses: Sequence[Any]) -> None:
    """Curves on one axis must share the spectrum convention and the time normalisation."""
    a0 = analyses[0]
    for a in analyses[1:]:
        for key, what in (("convention", "spectrum convention"), ("time_normalized", "time normalisation")):
            if a.options.get(key) != a0.options.get(key):
                raise InputError(
                    f"cannot draw {a0.name!r} and {a.name!r} on one axis: their {what} differs "
                    f"({a0.options.get(key)!r} vs {a.options.get(key)!r}); analyse both with the same --{key.replace('_', '-')} setting"
                )


def positive(x: np.ndarray) -> np.ndarray:
    """Non-positive values become NaN (gaps on a log axis rather than warnings)."""
    x = np.asarray(x, dtype=float)
    return np.where(x > 0, x, np.nan)


#: The note drawn where a log axis would have nothing to show.
ZERO_NOTE = "all values are 0 (no error): nothing to show on a log scale"


def log_or_note(ax: Any, values: Any, *, axis: str = "y") -> bool:
    """A log ``axis`` when some value is positive; else a linear one with :data:`ZERO_NOTE`.

    Zero error is a valid result (a deterministic pass, an alpha channel):
    it gets a figure that says so instead of matplotlib's "Data cannot be
    log-scaled".
    """
    v = np.asarray(values, dtype=float)
    if np.any(np.isfinite(v) & (v > 0)):
        (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
        return True
    (ax.set_ylim if axis == "y" else ax.set_xlim)(-1.0, 1.0)
    ax.text(0.5, 0.5, ZERO_NOTE, transform=ax.transAxes, ha="center", va="center", fontsize=6.5, wrap=True, gid="zero-note")
    return False


def units(analysis: Any) -> str:
    return " x s" if analysis.options.get("time_normalized") else ""


def power_label(analysis: Any) -> str:
    t = r" $\times$ s" if units(analysis) else ""
    if analysis.options.get("convention") == "paper":
        return r"error power $|\mathrm{FFT}(e)|^2$" + t
    return r"error power $|\mathrm{FFT}(e)|^2 / HW$" + t


def display_image(img: np.ndarray, *, rms: bool) -> np.ndarray:
    """An H x W display image from H x W or H x W x C (RMS or mean over channels)."""
    a = np.asarray(img, dtype=float)
    if a.ndim == 2:
        return a
    if a.shape[2] == 1:
        return a[:, :, 0]
    return np.sqrt(np.mean(a * a, axis=2)) if rms else a.mean(axis=2)
