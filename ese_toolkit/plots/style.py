"""Shared style and helpers of the figures: sizes, colours, fonts, legends, log axes.

Every figure module of :mod:`ese_toolkit.plots` draws with these, so the
figures look alike and zero error draws a note instead of failing.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._validate import check_choice
from ..errors import InputError
from ..spectra import convention_of
from .layout import legend_below

__all__ = [
    "BAND_PAIRS", "FIGURE_WIDTHS", "FIGURE_FORMATS", "BUDGETS", "COLORS", "STYLE", "ZERO_NOTE",
    "styled", "figure_width", "axes_height", "new_figure", "column_axes", "as_list", "place_legend", "color_of",
    "check_comparable", "COMPARABLE", "positive", "log_axis", "log_or_note", "units", "power_label", "display_image",
    "plain_math", "TIMES_SQRT_S", "OPTION_FLAGS",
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
    # Nearest-neighbour sampling commutes with the colour map: resample the data, then colour the drawn pixels only.
    "image.interpolation_stage": "data",
    # Titles at the top of the axes; no tick label is ever drawn there, so the automatic placement (a tick pass) is skipped.
    "axes.titley": 1.0,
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


def axes_height(width: float) -> float:
    """Height (inches) of the axes of a single-axes plot: wider than tall, not taller than 2.6 in."""
    return 0.56 * min(width, 4.6)


def new_figure(width: float, height: float) -> Any:
    """A figure with an Agg canvas and no layout engine (:mod:`.layout` places the axes once).

    Not registered with pyplot, so no GUI backend is imported and nothing is
    kept alive after the caller drops it.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="none")
    FigureCanvasAgg(fig)
    return fig


def column_axes(ax: Any, width: str | float | None, *, height: float | None = None) -> tuple[Any, bool]:
    """``(ax, own)``: the caller's axes, or the axes of a new column-wide single-axes figure (``own``).

    ``height``: the figure's height in inches; default the axes' height plus
    an inch for the legend below (:func:`axes_height`).
    """
    if ax is not None:
        return ax, False
    w = figure_width(width, "column")
    fig = new_figure(w, axes_height(w) + 1.0 if height is None else height)
    return fig.add_subplot(), True


def as_list(analyses: Any) -> list[Any]:
    """One analysis or a sequence of them, as a non-empty list."""
    items = [analyses] if hasattr(analyses, "ese_columns") else list(analyses)
    if not items:
        raise InputError("expected at least one analysis; got none")
    for a in items:
        if not hasattr(a, "ese_columns") or not hasattr(a, "expected_mse"):
            raise InputError(f"expected Analysis results (from ese_toolkit.analyze or load); got {type(a).__name__}")
    return items


def place_legend(ax: Any, own: bool, *, title: str | None = None) -> None:
    """Below the axes for a figure made here (never hides data; lays the figure out), else inside at the best place."""
    if own:
        legend_below(ax.figure, ax, axes_height=axes_height(ax.figure.get_figwidth()), title=title)
    else:
        ax.legend(loc="best", alignment="left", title=title)


def color_of(i: int) -> str:
    return COLORS[i % len(COLORS)]


#: What must agree between analyses drawn on one axis: ``quantity -> ((option, what it is), ...)``.
#: The MSE is raw in every analysis (time normalisation touches the spectra, SDpp and error images only).
COMPARABLE = {
    "spectra": (("convention", "spectrum convention"), ("time_normalized", "time normalisation")),
    "images": (("time_normalized", "time normalisation"),),
    "mse": (("relative", "relative error"),),
}


#: The ``ese analyze`` option that sets each option of :data:`COMPARABLE`.
OPTION_FLAGS = {"convention": "--convention", "time_normalized": "--time-normalize (or --no-time-normalize)", "relative": "--relative"}


def check_comparable(analyses: Sequence[Any], quantity: str = "spectra") -> None:
    """Curves or images on one axis or colour scale must share the options that set their unit (:data:`COMPARABLE`)."""
    a0 = analyses[0]
    for a in analyses[1:]:
        for key, what in COMPARABLE[quantity]:
            if (a.options.get(key) or False) != (a0.options.get(key) or False):
                raise InputError(
                    f"cannot draw {a0.name!r} and {a.name!r} on one axis: their {what} differs "
                    f"({a0.options.get(key)!r} vs {a.options.get(key)!r}); analyse both with the same {OPTION_FLAGS.get(key, '--' + key.replace('_', '-'))} setting"
                )


def positive(x: np.ndarray) -> np.ndarray:
    """Non-positive values become NaN (gaps on a log axis rather than warnings)."""
    x = np.asarray(x, dtype=float)
    return np.where(x > 0, x, np.nan)


#: The note drawn where a log axis would have nothing to show.
ZERO_NOTE = "all values are 0 (no error): nothing to show on a log scale"


_SUPERSCRIPT = str.maketrans("0123456789-", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079\u207b")
_MATHDEFAULT = re.compile(r"\$\\mathdefault\{(.*)\}\$")

#: Units suffix of a quantity times the square root of seconds (time-normalised errors).
TIMES_SQRT_S = " (\u00d7\u221as)"


def plain_math(label: str) -> str:
    r"""A log-axis tick label of matplotlib's (``$\mathdefault{2\times10^{-3}}$``) as plain Unicode text (``2×10⁻³``).

    Plain text is drawn without mathtext, whose parser took a fifth of the
    time of a log-axis figure; the glyphs are DejaVu Sans'.

    Examples
    --------
    >>> plain_math(r"$\mathdefault{10^{-3}}$"), plain_math(r"$\mathdefault{2.5\times10^{4}}$"), plain_math("0.5")
    ('10⁻³', '2.5×10⁴', '0.5')
    """
    m = _MATHDEFAULT.fullmatch(label)
    if m is None:
        return label
    inner = m.group(1).replace("\\times", "\u00d7")
    inner = re.sub(r"\^\{([^}]*)\}", lambda g: g.group(1).translate(_SUPERSCRIPT), inner)
    return "\u2212" + inner[1:] if inner.startswith("-") else inner


@functools.cache
def _log_tickers() -> tuple[type, type, type]:
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator

    class PlainLogFormatter(LogFormatterSciNotation):
        """Matplotlib's log formatter with labels in plain Unicode (no mathtext); decimals (``0.02``) when every tick lies in [0.01, 1000)."""

        def set_locs(self, locs: Any = None) -> None:
            self._ese_locs = [] if locs is None else list(locs)
            super().set_locs(locs)

        def __call__(self, x: float, pos: int | None = None) -> str:
            label = super().__call__(x, pos)
            locs = np.abs(np.asarray(getattr(self, "_ese_locs", None) or [x], dtype=float))
            if label and np.all((locs >= 0.01 * (1 - 1e-9)) & (locs < 1000.0)):
                return f"{x:g}"
            return plain_math(label)

    class InViewLogLocator(LogLocator):
        """Matplotlib's log locator returning only the ticks inside the view.

        The stock one also returns a decade or more beyond each end, and
        every location becomes a tick object that is positioned and
        labelled on each tick pass, then not drawn.
        """

        def __call__(self) -> np.ndarray:
            locs = np.asarray(super().__call__(), dtype=float)
            if self.axis is None:
                return locs
            lo, hi = sorted(self.axis.get_view_interval())
            return locs[(locs >= lo * (1 - 1e-9)) & (locs <= hi * (1 + 1e-9))]

    class EnoughLogLocator(InViewLogLocator):
        """Major ticks at 1, 2 and 5 x 10^k when the view spans under 2.5 decades, 1 to 9 under one decade.

        Matplotlib's default labels only the decades, which leaves an axis
        spanning 0.08 to 0.3 with a single label (or none).
        """

        def __call__(self) -> np.ndarray:
            if self.axis is not None:
                lo, hi = sorted(self.axis.get_view_interval())
                decades = math.log10(hi / lo) if lo > 0 and hi > 0 else 10.0
                self._subs = np.array([1.0]) if decades >= 2.5 else np.array([1.0, 2.0, 5.0]) if decades >= 0.9 else np.arange(1.0, 10.0)
            return super().__call__()

    return PlainLogFormatter, EnoughLogLocator, InViewLogLocator


def log_axis(axis: Any) -> None:
    """Give a log-scaled ``matplotlib.axis.Axis`` plain-text labels (``10⁻³``, ``2×10⁻²``), enough of them, and ticks in the view only.

    Decades are labelled; under 2.5 decades 2 and 5 x 10^k too, under one
    decade every 1-9 x 10^k (:class:`EnoughLogLocator`), so every axis has
    at least two labelled ticks. Minor ticks are not labelled.
    """
    from matplotlib.ticker import NullFormatter

    formatter, major, minor = _log_tickers()
    axis.set_major_locator(major(10.0))
    axis.set_minor_locator(minor(10.0, None))
    axis.set_major_formatter(formatter(10.0, labelOnlyBase=False, minor_thresholds=(math.inf, math.inf)))  # label every major tick
    axis.set_minor_formatter(NullFormatter())


def log_or_note(ax: Any, values: Any, *, axis: str = "y") -> bool:
    """A log ``axis`` when some value is positive; else a linear one with :data:`ZERO_NOTE`.

    Zero error is a valid result (a deterministic pass, an alpha channel):
    it gets a figure that says so instead of matplotlib's "Data cannot be
    log-scaled".
    """
    v = np.asarray(values, dtype=float)
    if np.any(np.isfinite(v) & (v > 0)):
        (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
        log_axis(ax.yaxis if axis == "y" else ax.xaxis)
        return True
    (ax.set_ylim if axis == "y" else ax.set_xlim)(-1.0, 1.0)
    ax.text(0.5, 0.5, ZERO_NOTE, transform=ax.transAxes, ha="center", va="center", fontsize=6.5, wrap=True, gid="zero-note")
    return False


def units(analysis: Any) -> str:
    """``" x s"`` when the analysis's spectra, SDpp and error images are time-normalised, else ``""`` (its MSE is raw either way)."""
    return " x s" if analysis.options.get("time_normalized") else ""


def power_label(analysis: Any) -> str:
    """The power axis label (plain text, no mathtext): ``error power |FFT(e)|² / HW``, ``× s`` when time-normalised."""
    t = " \u00d7 s" if units(analysis) else ""
    return convention_of(analysis.options.get("convention")).power_label + t


def display_image(img: np.ndarray, *, rms: bool) -> np.ndarray:
    """An H x W display image from H x W or H x W x C (RMS or mean over channels)."""
    a = np.asarray(img, dtype=float)
    if a.ndim == 2:
        return a
    if a.shape[2] == 1:
        return a[:, :, 0]
    return np.sqrt(np.mean(a * a, axis=2)) if rms else a.mean(axis=2)
