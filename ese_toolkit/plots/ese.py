"""The Error Spectrum Ensemble plot (Celarek et al. 2019, figures 1 and 5-8)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .layout import legend_below
from .style import axes_height, as_list, check_comparable, color_of, column_axes, log_or_note, place_legend, positive, power_label, styled

__all__ = ["plot_ese"]


def _band_pairs(analysis: Any) -> tuple[list[tuple[str, str]], str | None]:
    """Symmetric band pairs (outer first) and the unpaired middle band, if any."""
    labels = [b for b in dict.fromkeys(analysis.ese_columns["band"].tolist()) if b != "mean"]
    pairs = [(labels[i], labels[-1 - i]) for i in range(len(labels) // 2)]
    middle = labels[len(labels) // 2] if len(labels) % 2 else None
    return pairs, middle


@styled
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
    items = as_list(analyses)
    check_comparable(items)
    ax, own = column_axes(ax, width)
    for i, a in enumerate(items):
        c = color_of(i)
        f = np.asarray(a.frequencies, dtype=float)
        pairs, middle = _band_pairs(a)
        for lo, hi in pairs:
            ax.fill_between(f, positive(a.band(lo)), positive(a.band(hi)), color=c, alpha=0.16, linewidth=0,
                            label=f"_{a.name} {lo} / {hi}")
        if middle is not None:
            ax.plot(f, positive(a.band(middle)), color=c, linewidth=0.6, linestyle=":", label=f"_{a.name} {middle}")
        ax.plot(f, positive(a.band("mean")), color=c, linewidth=2.0, label=a.caption, gid=f"mean:{a.name}")
    log_or_note(ax, np.concatenate([np.asarray(a.ese_columns["power"], dtype=float) for a in items]))
    ax.set_xlabel("frequency (cycles per pixel)")
    ax.set_ylabel(power_label(items[0]))
    ax.set_xlim(0, max(float(np.max(a.frequencies)) for a in items))
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    if title:
        ax.set_title(title)
    ns = sorted({a.n for a in items})
    n_text = f"N={ns[0]}" if len(ns) == 1 else "N=" + ", ".join(str(a.n) for a in items)
    ax.text(0.99, 0.98, n_text, transform=ax.transAxes, ha="right", va="top", fontsize=7, gid="n-label")
    if legend:
        hint = "filled: bands " + ", ".join(f"{lo} / {hi}" for lo, hi in _band_pairs(items[0])[0]) + " %; thick: mean"
        place_legend(ax, own, title=hint)
    elif own:
        legend_below(ax.figure, ax, axes_height=axes_height(ax.figure.get_figwidth()), legend=False)
    return ax.figure
