"""Figures of analyses in the paper's style (matplotlib, loaded lazily; no display needed).

Every function takes :class:`~ese_toolkit.analysis.Analysis` results (fresh
from :func:`~ese_toolkit.analysis.analyze` or read back with
:func:`~ese_toolkit.analysis.load`) and returns a
:class:`matplotlib.figure.Figure`. Figures are built with the object API
(``matplotlib.figure.Figure``, no pyplot state), so they work headless, in
threads and in notebooks alike, and :func:`save_figure` writes them as PDF,
SVG or PNG.

Sizes fit a paper: :data:`FIGURE_WIDTHS` ``"column"`` (3.4 in, one column of
a two-column paper) and ``"double"`` (7 in, the full text width), with fonts
sized for print.

The figures:

- :func:`plot_ese`: the Error Spectrum Ensemble; linear frequency, log power,
  the band pairs 0-10/90-100, 10-20/80-90, 20-50/50-80 filled, the mean as a
  thick line, the paper's caption ``NAME (RMSE: x, s: y, t: SPPxSECs)`` in the
  legend and ``N=...`` on the plot. Several analyses share one axis.
- :func:`plot_sdpp` / :func:`plot_sdpp_grid`: the standard deviation per pixel
  with a colour bar, on a fixed or shared scale.
- :func:`plot_errors`: the lowest-, median- and highest-MSE error images on one
  symmetric diverging scale.
- :func:`plot_spectrum`: the mean 2D error power spectrum, log scale, DC centred.
- :func:`plot_mse`: the sorted per-render MSE with ``E[MSE]`` and its interval.
- :func:`plot_convergence`: the proxy's predicted ``E[MSE]`` against budget
  (``E / k`` at ``k`` times the budget), log-log, several algorithms.
- :func:`plot_error_expectation`: the poster's toy integration figure.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019
   (the ESE plot's style and the proxy prediction).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import check_choice
from .errors import InputError

__all__ = [
    "BAND_PAIRS",
    "ZERO_NOTE",
    "FIGURE_WIDTHS",
    "FIGURE_FORMATS",
    "BUDGETS",
    "PLOT_KINDS",
    "ANALYSIS_PLOTS",
    "plot_ese",
    "plot_sdpp",
    "plot_sdpp_grid",
    "plot_errors",
    "plot_spectrum",
    "plot_mse",
    "plot_convergence",
    "plot_error_expectation",
    "make_figure",
    "save_figure",
    "save_analysis_plots",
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

_COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442")
_STYLE = {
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


# ------------------------------------------------------------------- helpers


def _styled(func: Callable[..., Any]) -> Callable[..., Any]:
    """Build the figure under the toolkit's print style (fonts are fixed at creation)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        import matplotlib

        with matplotlib.rc_context(_STYLE):
            return func(*args, **kwargs)

    return wrapper


def _width(width: str | float | None, default: str) -> float:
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


def _plot_height(width: float, n_legend: int) -> float:
    """Height of a single-axes plot with its legend below: the axes stay wider than tall."""
    return 0.6 * min(width, 4.6) + 0.45 + 0.13 * n_legend


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _as_list(analyses: Any) -> list[Any]:
    """One analysis or a sequence of them, as a non-empty list."""
    items = [analyses] if hasattr(analyses, "ese") else list(analyses)
    if not items:
        raise InputError("expected at least one analysis; got none")
    for a in items:
        if not hasattr(a, "ese") or not hasattr(a, "expected_mse"):
            raise InputError(f"expected Analysis results (from ese_toolkit.analyze or load); got {type(a).__name__}")
    return items


def _legend(ax: Any, own: bool, **kw: Any) -> None:
    """Below the axes for a figure made here (never hides data), else inside at the best place."""
    if own:
        ax.figure.legend(handles=ax.get_legend_handles_labels()[0], loc="outside lower center", alignment="left", **kw)
    else:
        ax.legend(loc="best", alignment="left", **kw)


def _color(i: int) -> str:
    return _COLORS[i % len(_COLORS)]


def _check_comparable(analyses: Sequence[Any]) -> None:
    """Curves on one axis must share the spectrum convention and the time normalisation."""
    a0 = analyses[0]
    for a in analyses[1:]:
        for key, what in (("convention", "spectrum convention"), ("time_normalized", "time normalisation")):
            if a.options.get(key) != a0.options.get(key):
                raise InputError(
                    f"cannot draw {a0.name!r} and {a.name!r} on one axis: their {what} differs "
                    f"({a0.options.get(key)!r} vs {a.options.get(key)!r}); analyse both with the same --{key.replace('_', '-')} setting"
                )


def _positive(x: np.ndarray) -> np.ndarray:
    """Non-positive values become NaN (gaps on a log axis rather than warnings)."""
    x = np.asarray(x, dtype=float)
    return np.where(x > 0, x, np.nan)


#: The note drawn where a log axis would have nothing to show.
ZERO_NOTE = "all values are 0 (no error): nothing to show on a log scale"


def _log_or_note(ax: Any, values: Any, *, axis: str = "y") -> bool:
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


def _band_pairs(analysis: Any) -> tuple[list[tuple[str, str]], str | None]:
    """Symmetric band pairs (outer first) and the unpaired middle band, if any."""
    labels = [b for b in dict.fromkeys(analysis.ese["band"]) if b != "mean"]
    pairs = [(labels[i], labels[-1 - i]) for i in range(len(labels) // 2)]
    middle = labels[len(labels) // 2] if len(labels) % 2 else None
    return pairs, middle


def _units(analysis: Any) -> str:
    return " x s" if analysis.options.get("time_normalized") else ""


def _power_label(analysis: Any) -> str:
    t = r" $\times$ s" if _units(analysis) else ""
    if analysis.options.get("convention") == "paper":
        return r"error power $|\mathrm{FFT}(e)|^2$" + t
    return r"error power $|\mathrm{FFT}(e)|^2 / HW$" + t


def _scalar_image(img: np.ndarray, *, rms: bool) -> np.ndarray:
    """An H x W display image from H x W or H x W x C (RMS or mean over channels)."""
    a = np.asarray(img, dtype=float)
    if a.ndim == 2:
        return a
    if a.shape[2] == 1:
        return a[:, :, 0]
    return np.sqrt(np.mean(a * a, axis=2)) if rms else a.mean(axis=2)


def _sdpp_vmax(analyses: Sequence[Any], vmax: float | None) -> float:
    if vmax is not None:
        v = float(vmax)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"vmax must be a positive number; got {vmax!r}")
        return v
    tops = [float(np.quantile(_scalar_image(a.sdpp_image, rms=True), 0.995)) for a in analyses]
    top = max(tops)
    return top if top > 0 else 1.0


def _centred_spectrum(analysis: Any) -> np.ndarray:
    p = np.asarray(analysis.power_image, dtype=float)
    return p if analysis.options.get("convention") == "paper" else np.fft.fftshift(p)


def _centred_extent(h: int, w: int) -> list[float]:
    """Edges in cycles per pixel of a DC-centred spectrum (DC at index n // 2)."""
    fx = (np.arange(w) - w // 2) / w
    fy = (np.arange(h) - h // 2) / h
    return [fx[0] - 0.5 / w, fx[-1] + 0.5 / w, fy[0] - 0.5 / h, fy[-1] + 0.5 / h]


def _time_scale(analysis: Any) -> float:
    return float(analysis.options.get("time_scale") or 1.0) if analysis.options.get("time_normalized") else 1.0


def _resolve_budget(analyses: Sequence[Any], budget: str) -> str:
    check_choice("budget", budget, BUDGETS)
    if budget == "auto":
        if all(a.mean_time_s is not None for a in analyses):
            return "seconds"
        if all(a.mean_spp is not None for a in analyses):
            return "samples"
        return "renders"
    for a in analyses:
        if budget == "seconds" and a.mean_time_s is None:
            raise InputError(f"budget 'seconds' needs every render's time; {a.name!r} lacks it (use --budget samples or renders)")
        if budget == "samples" and a.mean_spp is None:
            raise InputError(f"budget 'samples' needs every render's spp; {a.name!r} lacks it (use --budget seconds or renders)")
    return budget


def _base_budget(analysis: Any, budget: str) -> float:
    return {"seconds": analysis.mean_time_s, "samples": analysis.mean_spp}.get(budget) or 1.0


# ---------------------------------------------------------------------- plots


@_styled
def plot_ese(
    analyses: Any,
    *,
    ax: Any = None,
    title: str | None = None,
    width: str | float | None = None,
    legend: bool = True,
) -> Any:
    """The Error Spectrum Ensemble plot in the paper's style.

    Linear frequency (cycles per pixel), log power; per analysis the band
    pairs (with the default borders 0-10 against 90-100, 10-20 against 80-90,
    20-50 against 50-80) filled in one hue, inner pairs darker, and the
    ensemble mean as a thick line. The legend carries the paper's caption
    (:attr:`Analysis.caption`), its title ``N=...``.

    Parameters
    ----------
    analyses
        One analysis or several (drawn on one axis for comparison; they must
        share convention and time normalisation).
    ax
        Axes to draw into; default: a new figure.
    title
        Axes title; default: none (the legend names the curves).
    width
        Figure width for a new figure: ``"column"`` (default), ``"double"`` or inches.
    legend
        Draw the legend.

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    .. [1] A. Celarek et al. Quantifying the Error of Light Transport
       Algorithms. CGF 38(4), EGSR 2019, figures 1 and 5-8.

    Examples
    --------
    >>> from ese_toolkit import analyze
    >>> rng = np.random.default_rng(0)
    >>> a = analyze([rng.normal(1, 0.1, (16, 16)) for _ in range(10)], np.ones((16, 16)), name="noise", workers=1)
    >>> fig = plot_ese(a)
    >>> ax = fig.axes[0]
    >>> ax.get_xscale(), ax.get_yscale(), fig.legends[0].get_texts()[0].get_text() == a.caption
    ('linear', 'log', True)
    """
    items = _as_list(analyses)
    _check_comparable(items)
    own = ax is None
    if own:
        w = _width(width, "column")
        fig = _figure(w, _plot_height(w, len(items) + 1))
        ax = fig.add_subplot()
    for i, a in enumerate(items):
        c = _color(i)
        f = np.asarray(a.frequencies, dtype=float)
        pairs, middle = _band_pairs(a)
        for lo, hi in pairs:
            ax.fill_between(f, _positive(a.band(lo)), _positive(a.band(hi)), color=c, alpha=0.16, linewidth=0,
                            label=f"_{a.name} {lo} / {hi}")
        if middle is not None:
            ax.plot(f, _positive(a.band(middle)), color=c, linewidth=0.6, linestyle=":", label=f"_{a.name} {middle}")
        ax.plot(f, _positive(a.band("mean")), color=c, linewidth=2.0, label=a.caption, gid=f"mean:{a.name}")
    _log_or_note(ax, np.concatenate([np.asarray(a.ese["power"], dtype=float) for a in items]))
    ax.set_xlabel("frequency (cycles per pixel)")
    ax.set_ylabel(_power_label(items[0]))
    ax.set_xlim(0, max(float(np.max(a.frequencies)) for a in items))
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    if title:
        ax.set_title(title)
    ns = sorted({a.n for a in items})
    n_text = f"N={ns[0]}" if len(ns) == 1 else "N=" + ", ".join(str(a.n) for a in items)
    ax.text(0.99, 0.98, n_text, transform=ax.transAxes, ha="right", va="top", fontsize=7, gid="n-label")
    if legend:
        hint = "filled: bands " + ", ".join(f"{lo} / {hi}" for lo, hi in _band_pairs(items[0])[0]) + " %; thick: mean"
        _legend(ax, own, title=hint)
    return ax.figure


@_styled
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
    (a,) = _as_list(analysis)[:1]
    top = _sdpp_vmax([a], vmax)
    if ax is None:
        w = FIGURE_WIDTHS["column"] * 0.75
        fig = _figure(w, w * a.height / a.width * 0.92 + 0.25)
        ax = fig.add_subplot()
    img = _scalar_image(a.sdpp_image, rms=True)
    im = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=top)
    ax.set_title(f"SDpp: {a.name}")
    ax.set_axis_off()
    if colorbar:
        cb = ax.figure.colorbar(im, ax=ax, shrink=0.9, extend="max" if img.max() > top else "neither")
        cb.ax.tick_params(labelsize=6)
        cb.set_label("SDpp" + (r" ($\times\sqrt{\mathrm{s}}$)" if _units(a) else ""))
    return ax.figure


@_styled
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
    items = _as_list(analyses)
    top = _sdpp_vmax(items, vmax)
    n = len(items)
    w = _width(width, "column" if n <= 2 else "double")
    aspect = max(a.height / a.width for a in items)
    fig = _figure(w, (w - 0.45) / n * aspect + 0.3)
    axes = fig.subplots(1, n, squeeze=False)[0]
    im = None
    clipped = False
    for ax, a in zip(axes, items):
        img = _scalar_image(a.sdpp_image, rms=True)
        clipped |= bool(img.max() > top)
        im = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=top)
        ax.set_title(a.name)
        ax.set_axis_off()
    cb = fig.colorbar(im, ax=list(axes), shrink=0.9, extend="max" if clipped else "neither")
    cb.ax.tick_params(labelsize=6)
    cb.set_label("SDpp" + (r" ($\times\sqrt{\mathrm{s}}$)" if _units(items[0]) else ""))
    return fig


@_styled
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
    items = _as_list(analyses)
    keys = ("lowest", "median", "highest")
    for a in items:
        missing = [k for k in keys if k not in a.examples]
        if missing:
            raise InputError(f"{a.name!r} holds no {', '.join(missing)} error image(s); analyse with examples=True")
    imgs = [[_scalar_image(a.examples[k], rms=False) for k in keys] for a in items]
    if vmax is None:
        allv = np.concatenate([np.abs(x).ravel() for row in imgs for x in row])
        top = float(np.quantile(allv, 0.995)) or 1.0
    else:
        top = _sdpp_vmax(items, vmax)
    w = _width(width, "double")
    aspect = max(a.height / a.width for a in items)
    fig = _figure(w, len(items) * ((w - 0.6) / 3 * aspect + 0.3))
    axes = fig.subplots(len(items), 3, squeeze=False)
    im = None
    for r, (a, row) in enumerate(zip(items, imgs)):
        order = np.argsort(a.mse, kind="stable")
        picks = {"lowest": order[0], "median": order[len(order) // 2], "highest": order[-1]}
        for c, (k, img) in enumerate(zip(keys, row)):
            ax = axes[r, c]
            im = ax.imshow(img, cmap=cmap, vmin=-top, vmax=top)
            i = picks[k]
            name = f"{a.name}: " if len(items) > 1 else ""
            ax.set_title(f"{name}{k} MSE {a.mse[i]:.3g}\n{a.files[i]}", fontsize=6.5)
            ax.set_axis_off()
    cb = fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.9, extend="both")
    cb.ax.tick_params(labelsize=6)
    cb.set_label("error $e_n$" + (r" ($\times\sqrt{\mathrm{s}}$)" if _units(items[0]) else ""))
    return fig


@_styled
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

    items = _as_list(analyses)
    _check_comparable(items)
    specs = [_centred_spectrum(a) for a in items]
    pos = np.concatenate([s[s > 0].ravel() for s in specs])
    zero = pos.size == 0
    norm = Normalize(0.0, 1.0) if zero else LogNorm(vmin=float(np.quantile(pos, 0.005)), vmax=float(pos.max()))
    n = len(items)
    w = _width(width, "column" if n == 1 else "double")
    aspect = max(s.shape[0] / s.shape[1] for s in specs)
    fig = _figure(w, (w - 0.5) / n * aspect + 0.45)
    axes = fig.subplots(1, n, squeeze=False)[0]
    im = None
    for ax, a, s in zip(axes, items, specs):
        im = ax.imshow(s if zero else np.where(s > 0, s, np.nan), cmap=cmap, norm=norm, origin="lower", extent=_centred_extent(*s.shape))
        if zero:
            ax.text(0.5, 0.5, ZERO_NOTE, transform=ax.transAxes, ha="center", va="center", fontsize=6.5, color="w", wrap=True, gid="zero-note")
        ax.set_title(a.name)
        ax.set_xlabel("fx (cycles/pixel)")
        ax.set_ylabel("fy (cycles/pixel)" if ax is axes[0] else "")
    cb = fig.colorbar(im, ax=list(axes), shrink=0.9)
    cb.ax.tick_params(labelsize=6)
    cb.set_label("mean power" + (r" ($\times$ s)" if _units(items[0]) else ""))
    return fig


@_styled
def plot_mse(analyses: Any, *, ax: Any = None, width: str | float | None = None) -> Any:
    """Sorted per-render MSE, with ``E[MSE]`` and its confidence interval.

    The x axis is the renders' percentile rank (``100 (i + 1/2) / N``), so sets
    of different size compare; the ensemble borders are dotted verticals. A
    long right tail is the sign of outliers (fireflies) that dominate
    ``E[MSE]``.

    Parameters
    ----------
    analyses
        One or more analyses (same convention and time normalisation).
    ax
        Axes to draw into; default: a new figure.
    width
        Figure width for a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    items = _as_list(analyses)
    _check_comparable(items)
    own = ax is None
    if own:
        w = _width(width, "column")
        fig = _figure(w, _plot_height(w, 2 * len(items) + 2))
        ax = fig.add_subplot()
    for i, a in enumerate(items):
        c = _color(i)
        m = np.sort(np.asarray(a.mse, dtype=float), kind="stable")
        x = 100.0 * (np.arange(m.size) + 0.5) / m.size
        e = a.expected_mse
        ax.plot(x, _positive(m), color=c, marker="o", markersize=2, linewidth=0.8, label=f"{a.name}: MSE_n, N={a.n}", gid=f"mse:{a.name}")
        ax.axhspan(e.low, e.high, color=c, alpha=0.15, linewidth=0)
        ax.axhline(e.value, color=c, linestyle="--", linewidth=1.0, gid=f"expected:{a.name}",
                   label=f"{a.name}: E[MSE] = {e.value:.3g} [{e.low:.3g}, {e.high:.3g}]" + ("" if e.reliable else " (unreliable)"))
    for b in items[0].options.get("borders") or ():
        ax.axvline(float(b), color="0.6", linestyle=":", linewidth=0.6)
    _log_or_note(ax, np.concatenate([np.asarray(a.mse, dtype=float) for a in items]))
    ax.set_xlim(0, 100)
    ax.set_xlabel("renders, sorted by MSE (percentile)")
    ax.set_ylabel("MSE" + (r" $\times$ s" if _units(items[0]) else ""))
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    e0 = items[0].expected_mse
    _legend(ax, own, title=f"dashed: E[MSE]; shaded: its {e0.confidence:.0%} interval\n({e0.method}); dotted: band borders")
    return ax.figure


@_styled
def plot_convergence(
    analyses: Any,
    *,
    budget: str = "auto",
    k_max: float = 1000.0,
    ax: Any = None,
    width: str | float | None = None,
) -> Any:
    """Predicted expected MSE against budget, from the proxy, log-log.

    The proxy with ``k`` times one short render's budget ``b`` has expected
    MSE ``E / k`` for an unbiased algorithm (:meth:`Analysis.proxy_prediction`),
    so each analysis is a line of slope -1 through ``(b, E)`` with its
    confidence band ``[low / k, high / k]``. With ``budget="seconds"`` the
    lines of several algorithms answer the equal-time question the paper
    replaces (which algorithm is better after T seconds), without equal-time
    renders. Time-normalised analyses are converted back to plain MSE. The
    prediction is only as good as the 1/k rate: biased or merely consistent
    algorithms (MCMC with a finite-budget normalisation) converge slower.

    Parameters
    ----------
    analyses
        One or more analyses.
    budget
        ``"samples"`` (``k * spp``), ``"seconds"`` (``k * t``), ``"renders"``
        (``k``) or ``"auto"`` (see :data:`BUDGETS`).
    k_max
        Largest budget multiple drawn, relative to the largest base budget.
    ax
        Axes to draw into; default: a new figure.
    width
        Figure width for a new figure.

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    .. [1] A. Celarek et al. Quantifying the Error of Light Transport
       Algorithms. CGF 38(4), EGSR 2019, section 3 (the proxy algorithm).
    """
    items = _as_list(analyses)
    kind = _resolve_budget(items, budget)
    try:
        k_top = float(k_max)
    except (TypeError, ValueError):
        raise InputError(f"k_max must be a number > 1; got {k_max!r}") from None
    if not (math.isfinite(k_top) and k_top > 1):
        raise InputError(f"k_max must be a number > 1; got {k_max!r}")
    own = ax is None
    if own:
        w = _width(width, "column")
        fig = _figure(w, _plot_height(w, len(items) + 1))
        ax = fig.add_subplot()
    bases = [_base_budget(a, kind) for a in items]
    x_max = max(bases) * k_top
    for i, (a, b) in enumerate(zip(items, bases)):
        c = _color(i)
        x = np.geomspace(b, x_max, 64)
        pred = a.proxy_prediction(x / b)
        ts = _time_scale(a)
        v = np.array([p.value for p in pred]) / ts
        lo = np.array([p.low for p in pred]) / ts
        hi = np.array([p.high for p in pred]) / ts
        ax.fill_between(x, lo, hi, color=c, alpha=0.2, linewidth=0)
        ax.plot(x, v, color=c, linewidth=1.4, label=a.name, gid=f"convergence:{a.name}")
        ax.plot([b], [v[0]], "o", color=c, markersize=3)
    ax.set_xscale("log")
    _log_or_note(ax, [a.expected_mse.value for a in items])
    ax.set_xlabel(BUDGETS[kind])
    ax.set_ylabel("predicted expected MSE")
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    conf = items[0].expected_mse.confidence
    _legend(ax, own, title=f"proxy prediction E[MSE] / k, {conf:.0%} band; dot: one short render")
    return ax.figure


@_styled
def plot_error_expectation(table: Any, *, ax: Any = None, title: str | None = None, width: str | float | None = None) -> Any:
    """The poster's "Error expectation" figure from :func:`ese_toolkit.experiments.error_expectation`.

    Three curves on log-log axes: the closed form ``Var / N`` (A), the
    traditional squared error of one ``N``-sample run (B, unstable), and the
    proxy's estimate (C, which follows A).

    Parameters
    ----------
    table
        A DataFrame with columns ``N``, ``closed_form``, ``traditional``, ``proxy``.
    ax
        Axes to draw into; default: a new figure.
    title
        Axes title.
    width
        Figure width for a new figure.

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    .. [1] A. Celarek. Quantifying the Convergence of Light-Transport
       Algorithms (poster), "Contribution: Error expectation".
    """
    cols = ("N", "closed_form", "traditional", "proxy")
    missing = [c for c in cols if c not in getattr(table, "columns", ())]
    if missing:
        raise InputError(f"expected a table with columns {', '.join(cols)}; missing {', '.join(missing)}")
    if ax is None:
        w = _width(width, "column")
        fig = _figure(w, w * 0.72)
        ax = fig.add_subplot()
    n = table["N"].to_numpy(dtype=float)
    ax.plot(n, _positive(table["traditional"].to_numpy(dtype=float)), color="0.55", linewidth=0.7, label="B: MSE of one N-sample run", gid="traditional")
    ax.plot(n, _positive(table["proxy"].to_numpy(dtype=float)), color=_COLORS[1], linewidth=1.3, label="C: proxy estimate mean((f - I)^2) / N", gid="proxy")
    ax.plot(n, table["closed_form"].to_numpy(dtype=float), color="k", linewidth=1.0, linestyle="--", label="A: closed form Var / N", gid="closed_form")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("samples N")
    ax.set_ylabel("MSE")
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    if title:
        ax.set_title(title)
    ax.legend(loc="lower left")
    return ax.figure


# -------------------------------------------------------------------- dispatch


def _kind_ese(items, **kw):
    return plot_ese(items, title=kw.get("title"), width=kw.get("width"))


def _kind_sdpp(items, **kw):
    return plot_sdpp_grid(items, vmax=kw.get("vmax"), width=kw.get("width"))


def _kind_errors(items, **kw):
    return plot_errors(items, width=kw.get("width"))


def _kind_spectrum(items, **kw):
    return plot_spectrum(items, width=kw.get("width"))


def _kind_mse(items, **kw):
    return plot_mse(items, width=kw.get("width"))


def _kind_convergence(items, **kw):
    return plot_convergence(items, budget=kw.get("budget") or "auto", width=kw.get("width"))


#: Figure kinds by name (``ese plot --kind``): ``name -> (function(analyses, **options), description)``.
PLOT_KINDS: dict[str, tuple[Callable[..., Any], str]] = {
    "ese": (_kind_ese, "Error Spectrum Ensemble: band pairs filled, mean thick, all analyses on one axis"),
    "sdpp": (_kind_sdpp, "standard deviation per pixel, side by side on a shared colour scale"),
    "errors": (_kind_errors, "lowest-, median- and highest-MSE error images, symmetric diverging scale"),
    "spectrum": (_kind_spectrum, "mean 2D error power spectrum, log scale, DC centred"),
    "mse": (_kind_mse, "sorted per-render MSE with E[MSE] and its interval"),
    "convergence": (_kind_convergence, "proxy prediction E[MSE]/k against budget, log-log"),
}


def make_figure(kind: str, analyses: Any, *, title: str | None = None, vmax: float | None = None,
                budget: str = "auto", width: str | float | None = None) -> Any:
    """One figure of :data:`PLOT_KINDS` for one or more analyses.

    Parameters
    ----------
    kind
        A key of :data:`PLOT_KINDS`.
    analyses
        One or more analyses.
    title
        ESE plot title.
    vmax
        Fixed top of the SDpp colour scale.
    budget
        Budget axis of the convergence plot.
    width
        ``"column"``, ``"double"`` or inches; default: per kind.

    Returns
    -------
    matplotlib.figure.Figure
    """
    check_choice("kind", kind, PLOT_KINDS)
    return PLOT_KINDS[kind][0](_as_list(analyses), title=title, vmax=vmax, budget=budget, width=width)


def save_figure(fig: Any, path: str | PathLike, *, dpi: float = 200) -> Path:
    """Write a figure as PDF, SVG or PNG (by suffix), without time stamps; returns the path.

    Raises
    ------
    InputError
        When the suffix is not ``.pdf``, ``.svg`` or ``.png``.
    """
    p = Path(path)
    fmt = p.suffix.lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise InputError(f"figure file must end in {', '.join('.' + f for f in FIGURE_FORMATS)}; got {p.name!r}")
    meta = {"png": {"Software": "ese-toolkit"}, "pdf": {"Creator": "ese-toolkit", "CreationDate": None}, "svg": {"Date": None}}[fmt]
    p.parent.mkdir(parents=True, exist_ok=True)
    import matplotlib

    with matplotlib.rc_context({"svg.hashsalt": "ese-toolkit"}):
        fig.savefig(p, format=fmt, dpi=dpi, metadata=meta)
    return p


#: Files :func:`save_analysis_plots` writes (stem -> kind); the report embeds them.
ANALYSIS_PLOTS = ("ese", "sdpp", "errors", "spectrum", "mse", "convergence")


def save_analysis_plots(
    analysis: Any,
    out_dir: str | PathLike,
    *,
    formats: Sequence[str] = ("png",),
    dpi: float = 200,
    kinds: Sequence[str] = ANALYSIS_PLOTS,
) -> list[Path]:
    """Write the standard figures of one analysis; returns the paths written.

    ``OUT/<kind>.<format>`` for each kind of :data:`ANALYSIS_PLOTS` (``errors``
    only when the analysis holds example error images) and each format.

    Parameters
    ----------
    analysis
        One analysis.
    out_dir
        Output folder (created).
    formats
        Any of ``"png"``, ``"pdf"``, ``"svg"``.
    dpi
        Resolution of PNG files.
    kinds
        Which figures.

    Returns
    -------
    list of pathlib.Path
    """
    (a,) = _as_list(analysis)[:1]
    fmts = [check_choice("format", f.lower().lstrip("."), FIGURE_FORMATS) for f in formats]
    for k in kinds:
        check_choice("kind", k, PLOT_KINDS)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for k in kinds:
        if k == "errors" and not all(x in a.examples for x in ("lowest", "median", "highest")):
            continue
        fig = make_figure(k, [a])
        for f in fmts:
            paths.append(save_figure(fig, out / f"{k}.{f}", dpi=dpi))
    return paths
