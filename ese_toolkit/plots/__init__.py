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
- :func:`plot_bias`: the mean error images and the bias² / variance split of
  each ``E[MSE]``; :func:`plot_thumbnails`: the reference and the mean renders.

The package is split by figure kind: :mod:`.ese`, :mod:`.images` (SDpp,
error images, 2D spectrum), :mod:`.mse`, :mod:`.prediction` (proxy
prediction against budget, the poster's error expectation), with the shared
style in :mod:`.style` and writing in :mod:`.save`. Zero error (a
deterministic pass, an alpha channel) draws every figure with
:data:`ZERO_NOTE` instead of a log axis.

Speed (issue 12): a figure made here has no layout engine; :mod:`.layout`
places its axes once, from one measurement of its labels, instead of
constrained layout's passes on every draw. Labels are plain text (log ticks
as ``10⁻³``, no mathtext parser), log axes compute only the ticks in view,
images are resampled before they are coloured, and PNGs are drawn on the
Agg canvas and written as RGB at zlib level :data:`PNG_COMPRESS_LEVEL`.
:func:`save_analysis_plots` draws half of the set in a forked child
(:mod:`.fork`) where two cores are usable.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019
   (the ESE plot's style and the proxy prediction).
"""

from __future__ import annotations

from .bias import plot_bias, plot_thumbnails
from .ese import plot_ese
from .images import plot_errors, plot_sdpp, plot_sdpp_grid, plot_spectrum
from .mse import plot_mse
from .prediction import plot_convergence, plot_error_expectation
from .save import ANALYSIS_PLOTS, DEFAULT_DPI, PLOT_KINDS, PNG_COMPRESS_LEVEL, figure_bytes, make_figure, save_analysis_plots, save_figure
from .style import BAND_PAIRS, BUDGETS, FIGURE_FORMATS, FIGURE_WIDTHS, ZERO_NOTE, as_list, new_figure


__all__ = [
    "BAND_PAIRS",
    "ZERO_NOTE",
    "FIGURE_WIDTHS",
    "FIGURE_FORMATS",
    "BUDGETS",
    "PLOT_KINDS",
    "ANALYSIS_PLOTS",
    "DEFAULT_DPI",
    "PNG_COMPRESS_LEVEL",
    "plot_ese",
    "plot_sdpp",
    "plot_sdpp_grid",
    "plot_errors",
    "plot_spectrum",
    "plot_mse",
    "plot_convergence",
    "plot_error_expectation",
    "plot_bias",
    "plot_thumbnails",
    "make_figure",
    "save_figure",
    "figure_bytes",
    "save_analysis_plots",
    "new_figure",
    "as_list",
]
