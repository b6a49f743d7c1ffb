"""Fixed layout of the figures: axes placed once, in inches, from one measurement of their labels.

Constrained layout solves the axes positions on every draw: it measures
every tick label, title and legend of the figure in two passes before
drawing them a third time, which was about 40% of the time of writing a PNG
(issue 12). The figures of this package have a known structure (one axes
with its legend below, or a grid of images with one colour bar), so their
positions are computed here once, when the figure is built:

1. the axes are put at a provisional position of their final size in
   inches (so the tick locators pick the ticks they will draw);
2. the labels, ticks and titles reaching beyond each axes box, and the
   legend, are measured once with an Agg renderer;
3. the axes, colour bar and legend are moved to their final positions, and
   the figure height is set to what they need. Axes sizes in inches do not
   change in step 3, so what was measured is what is drawn.

Saving then draws the figure once, with no layout engine.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "PAD",
    "GAP",
    "CBAR_WIDTH",
    "Margins",
    "agg_renderer",
    "decorations",
    "wrap_to",
    "text_width",
    "wrap_measured",
    "ellipsize",
    "legend_below",
    "fit_axes",
    "ImageGrid",
    "image_grid",
    "PANEL_DPI",
    "panel_image",
    "show_image",
]

#: Space between the figure edge and anything drawn (inches).
PAD = 0.05
#: Space between neighbouring elements: axes and legend, image panels, image and colour bar (inches).
GAP = 0.08
#: Width of a colour bar (inches).
CBAR_WIDTH = 0.11
#: Image pixels per inch of panel kept at least (print resolution): an image with at least twice as many is box-averaged
#: down by an integer factor before it is drawn (a 1920 x 1080 render in a 1.7-inch panel: 4 x 4 blocks).
PANEL_DPI = 300


@dataclass(frozen=True)
class Margins:
    """How far (inches) an axes' ticks, labels and title reach beyond its box on each side."""

    left: float = 0.0
    bottom: float = 0.0
    right: float = 0.0
    top: float = 0.0

    def max(self, other: Margins) -> Margins:
        return Margins(max(self.left, other.left), max(self.bottom, other.bottom),
                       max(self.right, other.right), max(self.top, other.top))


def agg_renderer(fig: Any) -> Any:
    """The figure's Agg renderer (an Agg canvas is attached when the figure has none); no GUI backend."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    return canvas.get_renderer()


def decorations(ax: Any, renderer: Any) -> Margins:
    """Measure how far ``ax``'s tick labels, axis labels and title reach beyond its box (inches)."""
    box = ax.get_window_extent(renderer)
    tight = ax.get_tightbbox(renderer, bbox_extra_artists=[])  # no lines, patches or spines: they stay inside
    if tight is None:
        return Margins()
    dpi = ax.figure.dpi
    return Margins(max(box.x0 - tight.x0, 0.0) / dpi, max(box.y0 - tight.y0, 0.0) / dpi,
                   max(tight.x1 - box.x1, 0.0) / dpi, max(tight.y1 - box.y1, 0.0) / dpi)


def wrap_to(text: str, width_in: float, fontsize: float) -> str:
    """``text`` wrapped (at spaces, each line separately) to about ``width_in`` inches at ``fontsize`` points.

    The width per character is DejaVu Sans' mean of about 0.5 em, an
    estimate: callers leave a margin.

    Examples
    --------
    >>> print(wrap_to("one two three four", 0.5, 10))
    one two
    three four
    """
    chars = max(int(width_in * 72.0 / (0.5 * fontsize)), 8)
    return "\n".join(textwrap.fill(line, chars) if line else line for line in text.split("\n"))


def text_width(text: str, fontsize: float, fig: Any) -> float:
    """The width in inches of one line of plain ``text`` at ``fontsize`` points, measured with the figure's Agg renderer."""
    from matplotlib.font_manager import FontProperties

    if not text:
        return 0.0
    w, _, _ = agg_renderer(fig).get_text_width_height_descent(text, FontProperties(size=fontsize), ismath=False)
    return float(w) / fig.dpi


#: What replaces the middle of a shortened name.
ELLIPSIS = "\u2026"


def ellipsize(text: str, width_in: float, fontsize: float, fig: Any) -> str:
    """``text`` whole if it fits in ``width_in`` inches, else its start and end joined by an ellipsis (measured).

    The middle goes, not the end: names that differ only at the end
    (``... seed set 1)``, ``... seed set 2)``) stay apart. Each line of a
    multi-line text is shortened on its own.
    """
    if "\n" in text:
        return "\n".join(ellipsize(line, width_in, fontsize, fig) for line in text.split("\n"))
    if text_width(text, fontsize, fig) <= width_in:
        return text
    lo, hi = 0, len(text) - 1
    while lo < hi:  # the most characters kept that fit
        mid = (lo + hi + 1) // 2
        if text_width(_shortened(text, mid), fontsize, fig) <= width_in:
            lo = mid
        else:
            hi = mid - 1
    return _shortened(text, lo)


def _shortened(text: str, keep: int) -> str:
    """``keep`` characters of ``text``: about 60% from its start, the rest from its end, an ellipsis between."""
    head = (3 * keep + 4) // 5
    tail = keep - head
    return text[:head].rstrip() + ELLIPSIS + (text[len(text) - tail:].lstrip() if tail else "")


def wrap_measured(text: str, width_in: float, fontsize: float, fig: Any) -> str:
    """``text`` wrapped at spaces so that every line fits in ``width_in`` inches (measured; nothing is cut).

    A single word wider than the line is broken after the widest prefix that fits.
    """
    out: list[str] = []
    for para in text.split("\n"):
        line = ""
        for word in para.split(" "):
            cand = f"{line} {word}" if line else word
            if text_width(cand, fontsize, fig) <= width_in or not line and len(word) <= 1:
                line = cand
                continue
            if line:
                out.append(line)
            while len(word) > 1 and text_width(word, fontsize, fig) > width_in:
                k = max(1, next((i for i in range(len(word) - 1, 0, -1) if text_width(word[:i], fontsize, fig) <= width_in), 1))
                out.append(word[:k])
                word = word[k:]
            line = word
        out.append(line)
    return "\n".join(out)


def _set_height(fig: Any, height: float) -> None:
    fig.set_size_inches(fig.get_figwidth(), height, forward=False)


def _fontsize(key: str) -> float:
    from matplotlib import rcParams
    from matplotlib.font_manager import FontProperties

    return FontProperties(size=rcParams[key]).get_size_in_points()


def legend_below(fig: Any, ax: Any, *, axes_height: float, title: str | None = None, legend: bool = True) -> Any:
    """Lay out a one-axes figure with its legend below: the axes ``axes_height`` inches tall.

    The figure keeps its width; its height becomes what the axes, their
    labels and the legend need. The legend title is wrapped to the figure
    width. Returns the legend (``None`` with ``legend=False``: the axes
    alone are laid out).
    """
    width = fig.get_figwidth()
    if title:
        title = wrap_measured(title, width - 2 * PAD - 0.15, _fontsize("legend.title_fontsize"), fig)
    provisional = axes_height + 1.2
    _set_height(fig, provisional)
    ax.set_position([0.6 / width, 0.7 / provisional, (width - 0.8) / width, axes_height / provisional])
    handles, labels = ax.get_legend_handles_labels()
    fs = _fontsize("legend.fontsize")
    # room beside each label: the handle (2 em), its pad (0.8 em) and the legend's border pads (about 1.4 em)
    labels = [wrap_measured(lb, width - 2 * PAD - 4.4 * fs / 72.0, fs, fig) for lb in labels]
    leg = fig.legend(handles, labels, loc="lower center", alignment="left", title=title, bbox_to_anchor=(0.5, 0.0)) if legend else None
    renderer = agg_renderer(fig)
    m = decorations(ax, renderer)
    lh = leg.get_window_extent(renderer).height / fig.dpi if leg is not None and (handles or title) else 0.0
    height = PAD + m.top + axes_height + m.bottom + (GAP + lh if lh else 0.0) + PAD
    _set_height(fig, height)
    ax.set_position([(PAD + m.left) / width, (height - PAD - m.top - axes_height) / height,
                     max(width - 2 * PAD - m.left - m.right, 0.2) / width, axes_height / height])
    if leg is not None:
        leg.set_bbox_to_anchor((0.5, PAD / height), transform=fig.transFigure)
    return leg


def fit_axes(fig: Any, ax: Any) -> None:
    """Fit one axes and its labels into the figure (fixed size): measured once, placed once."""
    width, height = fig.get_size_inches()
    ax.set_position([0.6 / width, 0.45 / height, (width - 0.7) / width, (height - 0.6) / height])
    m = decorations(ax, agg_renderer(fig))
    w = max(width - 2 * PAD - m.left - m.right, 0.2)
    h = max(height - 2 * PAD - m.bottom - m.top, 0.2)
    ax.set_position([(PAD + m.left) / width, (PAD + m.bottom) / height, w / width, h / height])


@dataclass
class ImageGrid:
    """A grid of image axes (``axes[row][col]``, height / width = ``aspect``) with one colour bar (``cax``) on the right.

    Made by :func:`image_grid` at a provisional position; draw into it, make
    the colour bar with ``fig.colorbar(im, cax=grid.cax)``, then call
    :meth:`finish` once to measure the titles, labels and colour bar ticks
    and place everything.
    """

    fig: Any
    axes: list[list[Any]]
    cax: Any  # None without a colour bar
    aspect: float
    cbar_shrink: float = 1.0

    def title(self, ax: Any, text: str, *, fontsize: float | None = None) -> Any:
        """Set ``ax``'s title, each line shortened with an ellipsis (:func:`ellipsize`) to the panel's width, so neighbours never overlap."""
        fs = _fontsize("axes.titlesize") if fontsize is None else float(fontsize)
        width = ax.get_position().width * self.fig.get_figwidth() - 0.02
        return ax.set_title(ellipsize(text, width, fs, self.fig), fontsize=fs)

    def finish(self) -> None:
        """Measure the decorations once and move the axes to their final positions."""
        renderer = agg_renderer(self.fig)
        m = Margins()
        for ax in self.axes[0]:
            m = m.max(decorations(ax, renderer))
        room = decorations(self.cax, renderer).right + 0.02 if self.cax is not None else 0.0
        _place_grid(self.fig, self.axes, self.cax, self.aspect, margins=m, cbar_room=room, cbar_shrink=self.cbar_shrink)


def image_grid(fig: Any, nrows: int, ncols: int, aspect: float, *, labelled: bool = False, colorbar: bool = True,
               cbar_shrink: float = 1.0) -> ImageGrid:
    """An :class:`ImageGrid` of ``nrows x ncols`` axes in ``fig``, provisionally placed.

    The figure keeps its width; :meth:`ImageGrid.finish` sets its height to
    what the grid needs. ``labelled`` grids keep their ticks and labels
    (room is guessed for them until measured).
    """
    axes = [[fig.add_axes((0.0, 0.0, 1.0, 1.0)) for _ in range(ncols)] for _ in range(nrows)]
    cax = fig.add_axes((0.0, 0.0, 1.0, 1.0)) if colorbar else None
    guess = Margins(0.45, 0.3, 0.05, 0.2) if labelled else Margins(top=0.2)
    _place_grid(fig, axes, cax, aspect, margins=guess, cbar_room=0.45 if colorbar else 0.0, cbar_shrink=cbar_shrink)
    return ImageGrid(fig, axes, cax, aspect, cbar_shrink)


def _place_grid(fig: Any, axes: Sequence[Sequence[Any]], cax: Any, aspect: float, *, margins: Margins,
                cbar_room: float, cbar_shrink: float) -> None:
    """Panels of equal size left to right, rows top to bottom, each with ``margins`` around it; the bar at the right."""
    nrows, ncols = len(axes), len(axes[0])
    width = fig.get_figwidth()
    cell_extra = margins.left + margins.right
    inner = width - 2 * PAD - (GAP + CBAR_WIDTH + cbar_room if cax is not None else 0.0)
    pw = max((inner - ncols * cell_extra - (ncols - 1) * GAP) / ncols, 0.2)
    ph = pw * aspect
    row = margins.top + ph + margins.bottom
    height = 2 * PAD + nrows * row + (nrows - 1) * GAP
    _set_height(fig, height)
    for r, line in enumerate(axes):
        y = height - PAD - r * (row + GAP) - margins.top - ph
        for c, ax in enumerate(line):
            x = PAD + margins.left + c * (pw + cell_extra + GAP)
            ax.set_position([x / width, y / height, pw / width, ph / height])
    if cax is None:
        return
    low = height - PAD - (nrows - 1) * (row + GAP) - margins.top - ph
    span = (height - PAD - margins.top) - low
    ch = span * cbar_shrink
    x = PAD + ncols * (pw + cell_extra) + (ncols - 1) * GAP + GAP
    cax.set_position([x / width, (low + (span - ch) / 2) / height, CBAR_WIDTH / width, ch / height])


def _block_mean(a: np.ndarray, f: int, rms: bool) -> np.ndarray:
    """Mean (or root mean square) of each ``f x f`` block of the first two axes; NaN ignored, partial edge blocks allowed."""
    h, w = a.shape[:2]
    hb, wb = -(-h // f), -(-w // f)
    x = np.asarray(a, dtype=np.float64)
    x = x * x if rms else x
    if hb * f != h or wb * f != w:
        x = np.pad(x, [(0, hb * f - h), (0, wb * f - w)] + [(0, 0)] * (a.ndim - 2), constant_values=np.nan)
    ok = np.isfinite(x)
    if ok.all():
        out = x.reshape(hb, f, wb, f, *a.shape[2:]).sum(axis=3).sum(axis=1) / float(f * f)
    else:
        v = np.where(ok, x, 0.0).reshape(hb, f, wb, f, *a.shape[2:]).sum(axis=3).sum(axis=1)
        n = ok.reshape(hb, f, wb, f, *a.shape[2:]).sum(axis=3).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(n > 0, v / n, np.nan)
    return np.sqrt(out) if rms else out


def panel_image(img: np.ndarray, ax: Any, *, rms: bool = False, dpi: float | None = None) -> tuple[np.ndarray, int]:
    """``img`` box-averaged by the largest integer factor that keeps ``dpi`` (:data:`PANEL_DPI`) image pixels per inch of ``ax``.

    Drawing a 2-megapixel image into a panel two inches wide makes Agg
    resample every pixel of it, most of the cost of the image figures at
    renderer resolutions; averaging blocks first (linear data, so it is the
    mean the eye sees; ``rms`` for standard deviations) keeps print
    resolution and costs a fraction. Images smaller than twice that are
    returned as they are (factor 1).

    Examples
    --------
    >>> from matplotlib.figure import Figure
    >>> ax = Figure(figsize=(2, 2)).add_axes((0, 0, 1, 1))
    >>> small, f = panel_image(np.ones((40, 60)), ax)
    >>> f, small.shape
    (1, (40, 60))
    >>> big, f = panel_image(np.arange(3000 * 2000.0).reshape(2000, 3000), ax)
    >>> f, big.shape, float(big[0, 0]) == float(np.arange(3000 * 2000.0).reshape(2000, 3000)[:5, :5].mean())
    (5, (400, 600), True)
    """
    a = np.asarray(img)
    pos = ax.get_position()
    fig = ax.figure
    inches = min(pos.width * fig.get_figwidth(), pos.height * fig.get_figheight() * a.shape[1] / max(a.shape[0], 1))
    need = max(1.0, inches * (PANEL_DPI if dpi is None else float(dpi)))
    f = int(a.shape[1] // need)
    if f < 2:
        return a, 1
    return _block_mean(a, f, rms), f


def show_image(ax: Any, img: np.ndarray, *, rms: bool = False, extent: Sequence[float] | None = None, **kwargs: Any) -> Any:
    """``ax.imshow`` of :func:`panel_image`'s reduction, placed on the full image's pixel (or given) coordinates.

    The axes limits are the full image's, so overlays drawn in pixel
    coordinates land where they would on the unreduced image.
    """
    a = np.asarray(img)
    h, w = a.shape[:2]
    small, f = panel_image(a, ax, rms=rms)
    if f == 1:
        return ax.imshow(a, extent=extent, **kwargs)
    hb, wb = small.shape[:2]
    if extent is None:
        full = (-0.5, w - 0.5, h - 0.5, -0.5)
        drawn = (-0.5, wb * f - 0.5, hb * f - 0.5, -0.5)
    else:
        x0, x1, y0, y1 = (float(v) for v in extent)
        full = (x0, x1, y0, y1)
        drawn = (x0, x0 + (x1 - x0) * wb * f / w, y0, y0 + (y1 - y0) * hb * f / h)
    im = ax.imshow(small, extent=drawn, **kwargs)
    ax.set_xlim(full[0], full[1])
    ax.set_ylim(full[2], full[3])
    return im
