"""Figures by kind (``ese plot --kind``), writing them, and the standard set of an analysis."""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable, Iterator, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from .._validate import check_choice, check_positive_int
from ..errors import InputError
from .bias import plot_bias, plot_thumbnails
from .ese import plot_ese
from .images import plot_errors, plot_sdpp_grid, plot_spectrum
from .mse import plot_mse
from .prediction import plot_convergence
from .style import FIGURE_FORMATS, as_list

__all__ = ["PLOT_KINDS", "ANALYSIS_PLOTS", "DEFAULT_DPI", "PNG_COMPRESS_LEVEL", "make_figure", "figure_bytes", "save_figure", "save_analysis_plots"]

#: Resolution of PNG figures written by default (dots per inch; a column-wide
#: figure is then about 510 pixels wide, sharp on screen and in the report).
DEFAULT_DPI = 150

#: zlib level of PNG figures: 1 writes the noise-like SDpp and error images three times
#: faster than the usual 6, and no larger (noise does not compress).
PNG_COMPRESS_LEVEL = 1

_META = {"png": {"Software": "ese-toolkit"}, "pdf": {"Creator": "ese-toolkit", "CreationDate": None}, "svg": {"Date": None}}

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


def _kind_bias(items, **kw):
    return plot_bias(items, width=kw.get("width"))


def _kind_thumbnails(items, **kw):
    return plot_thumbnails(items, width=kw.get("width"))


#: Figure kinds by name (``ese plot --kind``): ``name -> (function(analyses, **options), description)``.
PLOT_KINDS: dict[str, tuple[Callable[..., Any], str]] = {
    "ese": (_kind_ese, "Error Spectrum Ensemble: band pairs filled, mean thick, all analyses on one axis"),
    "sdpp": (_kind_sdpp, "standard deviation per pixel, side by side on a shared colour scale"),
    "errors": (_kind_errors, "lowest-, median- and highest-MSE error images, symmetric diverging scale"),
    "spectrum": (_kind_spectrum, "mean 2D error power spectrum, log scale, DC centred"),
    "mse": (_kind_mse, "sorted per-render MSE with E[MSE] and its interval"),
    "convergence": (_kind_convergence, "proxy prediction E[MSE]/k against budget, log-log (lines for unbiased, varying sets compared)"),
    "bias": (_kind_bias, "mean error images on one symmetric scale and the bias\u00b2 / variance split of each E[MSE]"),
    "thumbnails": (_kind_thumbnails, "the reference and the mean render of each analysis, one exposure"),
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
    return PLOT_KINDS[kind][0](as_list(analyses), title=title, vmax=vmax, budget=budget, width=width)


def _png_bytes(fig: Any, dpi: float) -> bytes:
    """Draw on the figure's Agg canvas and encode RGB (the background is opaque) at :data:`PNG_COMPRESS_LEVEL`."""
    import io

    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image, PngImagePlugin

    buf = io.BytesIO()
    canvas = fig.canvas
    if type(canvas) is not FigureCanvasAgg or fig.get_facecolor()[3] < 1:  # a GUI canvas (TkAgg, QtAgg, ...), a transparent figure
        fig.savefig(buf, format="png", dpi=dpi, metadata=_META["png"], pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
        return buf.getvalue()
    old = fig.dpi
    fig.set_dpi(dpi)
    try:
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
    finally:
        fig.set_dpi(old)
    opaque = bool(rgba[..., 3].min() == 255)
    image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else rgba)
    info = PngImagePlugin.PngInfo()
    info.add_text("Software", _META["png"]["Software"])
    image.save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL, pnginfo=info, dpi=(dpi, dpi))
    return buf.getvalue()


def figure_bytes(fig: Any, fmt: str, *, dpi: float = DEFAULT_DPI) -> bytes:
    """A figure as PNG, PDF or SVG bytes, without time stamps (PNG: RGB, zlib level :data:`PNG_COMPRESS_LEVEL`).

    Examples
    --------
    >>> from ese_toolkit.plots import new_figure
    >>> fig = new_figure(2.0, 1.0)
    >>> _ = fig.add_subplot().plot([0, 1])
    >>> data = figure_bytes(fig, "png", dpi=50)
    >>> data[:8] == b"\\x89PNG\\r\\n\\x1a\\n", int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    (True, 100, 50)
    """
    check_choice("format", fmt, FIGURE_FORMATS)
    if fmt == "png":
        return _png_bytes(fig, dpi)
    import io

    import matplotlib

    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "ese-toolkit"}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=_META[fmt])
    return buf.getvalue()


def save_figure(fig: Any, path: str | PathLike, *, dpi: float = DEFAULT_DPI) -> Path:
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
    data = figure_bytes(fig, fmt, dpi=dpi)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(data)
    return p


#: Files :func:`save_analysis_plots` writes (stem -> kind); the report embeds them.
#: (No ``convergence``: the prediction of one analysis alone is a slope -1 line through its point; see
#: :func:`~ese_toolkit.plots.prediction.prediction_refused`.)
ANALYSIS_PLOTS = ("ese", "sdpp", "errors", "spectrum", "mse", "bias", "thumbnails")


def _preload() -> None:
    """Import what drawing and writing a PNG needs, so a forked child imports nothing."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    from PIL import Image, PngImagePlugin  # noqa: F401

    Image.preinit()


def save_analysis_plots(
    analysis: Any,
    out_dir: str | PathLike,
    *,
    formats: Sequence[str] = ("png",),
    dpi: float = DEFAULT_DPI,
    kinds: Sequence[str] = ANALYSIS_PLOTS,
    workers: int | None = None,
    alongside: Callable[[], object] | None = None,
    alongside_cost: float = 0.0,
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
    workers
        ``2``: draw half of the figures in a forked child process, at the
        same time (:func:`ese_toolkit.plots.fork.run_split`; where
        ``os.fork`` exists and two cores are usable, else as ``1``);
        ``1``: all in this process. Default: ``2``. The files are the same
        either way.
    alongside, alongside_cost
        Work of this process that needs no figure (:meth:`Analysis.save
        <ese_toolkit.analysis.Analysis.save>` writes the tables and EXR
        files there) and its estimated CPU seconds: called once, while the
        child draws (after the fork, before this process' part; figures are
        split so that both sides take about as long), else before drawing.

    Returns
    -------
    list of pathlib.Path
        In the order of ``kinds``, then ``formats``.
    """
    from .fork import kind_cost, run_split

    (a,) = as_list(analysis)[:1]
    fmts = [check_choice("format", f.lower().lstrip("."), FIGURE_FORMATS) for f in formats]
    for k in kinds:
        check_choice("kind", k, PLOT_KINDS)
    n = 2 if workers is None else check_positive_int("workers", workers)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = [k for k in dict.fromkeys(kinds)
            if k != "errors" or all(x in a.examples for x in ("lowest", "median", "highest"))]

    def draw(part: Sequence[str]) -> None:
        for k in part:
            fig = make_figure(k, [a])
            for f in fmts:
                save_figure(fig, out / f"{k}.{f}", dpi=dpi)

    mp = getattr(a, "width", 0) * getattr(a, "height", 0) / 1e6  # image panels cost more per megapixel
    with _older_objects_frozen():
        if n >= 2 and (len(todo) >= 2 or (todo and alongside is not None)):
            _preload()
            run_split(todo, draw, cost=lambda k: kind_cost(k, mp) * len(fmts), alongside=alongside, alongside_cost=alongside_cost)
        else:
            if alongside is not None:
                alongside()
            draw(todo)
    return [out / f"{k}.{f}" for k in todo for f in fmts]


@contextlib.contextmanager
def _older_objects_frozen() -> Iterator[None]:
    """Leave the objects that exist before drawing out of the garbage collector's passes while it draws.

    Drawing makes many short-lived objects; in a fresh process (just after
    the analysis and the matplotlib import) they trigger a full collection
    that walks every object of the process, about 0.1 s of the first
    figure set. ``gc.freeze`` also keeps a forked child's collections off
    the pages it shares with this process. Nothing is changed when the
    caller has frozen objects itself.
    """
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
