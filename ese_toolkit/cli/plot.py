"""``ese plot``: figures of saved analyses, as PDF, SVG or PNG."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ._common import guarded
from .app import app

__all__ = ["plot_cli", "plot_files", "is_convergence_folder"]

_KIND_HELP = (
    "Which figure: 'ese' (the Error Spectrum Ensemble, all analyses on one axis), 'sdpp' (standard deviation "
    "per pixel, shared colour scale), 'errors' (lowest/median/highest-MSE error images), 'spectrum' (mean 2D "
    "power spectrum), 'mse' (sorted per-render MSE with E[MSE] and its interval), 'convergence' (predicted "
    "E[MSE] against budget, log-log, for two or more unbiased analyses), 'bias' (mean error images and the "
    "bias\u00b2 / variance split), 'thumbnails' (reference and mean renders), or 'all' (one file per kind: "
    "OUT_<kind>.<suffix>). Folders written by `ese convergence --out` draw their three-panel convergence figure."
)


def is_convergence_folder(folder: Path) -> bool:
    """A folder written by ``ese convergence --out`` (convergence.json, no summary.json)."""
    return (folder / "convergence.json").is_file() and not (folder / "summary.json").is_file()


def _convergence_figure(folders: list[Path], out: Path, *, kind: str, dpi: float) -> list[Path]:
    """The three-panel figure of convergence folders (``--kind`` ese, convergence or all)."""
    from ..errors import InputError
    from ..plots import save_figure
    from ..rates import load_convergence
    from ..rates.plots import plot_convergence_study

    if kind not in ("ese", "convergence", "all"):
        raise InputError(f"convergence folders draw one figure (--kind convergence); got --kind {kind}")
    return [save_figure(plot_convergence_study([load_convergence(f) for f in folders]), out, dpi=dpi)]


def plot_files(
    folders: list[Path],
    out: Path,
    *,
    kind: str = "ese",
    vmax: float | None = None,
    budget: str = "auto",
    width: str | None = None,
    title: str | None = None,
    dpi: float = 200,
) -> list[Path]:
    """Load saved analyses and write the figure(s); returns the paths written."""
    from ..analysis import load
    from ..errors import InputError
    from ..plots import PLOT_KINDS, make_figure, save_figure

    if not folders:
        raise InputError("give at least one analysis folder (written by `ese analyze --out`)")
    if out.suffix.lower() not in (".pdf", ".svg", ".png"):
        raise InputError(f"--out must end in .pdf, .svg or .png (the suffix picks the format); got {out.name!r}")
    if kind != "all" and kind not in PLOT_KINDS:
        raise InputError(f"--kind must be one of {', '.join(repr(k) for k in (*PLOT_KINDS, 'all'))}; got {kind!r}")
    conv = [is_convergence_folder(f) for f in folders]
    if any(conv) and not all(conv):
        raise InputError("give analysis folders (ese analyze --out) or convergence folders (ese convergence --out), not both in one figure")
    if all(conv):
        return _convergence_figure(folders, out, kind=kind, dpi=dpi)
    analyses = [load(f) for f in folders]
    w: str | float | None = width
    if width is not None and width not in ("column", "double"):
        try:
            w = float(width)
        except ValueError:
            raise InputError(f"--width must be 'column', 'double' or inches; got {width!r}") from None
    kinds = list(PLOT_KINDS) if kind == "all" else [kind]
    paths = []
    for k in kinds:
        if k == "errors" and kind == "all" and not all(a.examples for a in analyses):
            continue
        target = out.with_name(f"{out.stem}_{k}{out.suffix}") if kind == "all" else out
        fig = make_figure(k, analyses, title=title, vmax=vmax, budget=budget, width=w)
        paths.append(save_figure(fig, target, dpi=dpi))
    return paths


@app.command("plot")
@guarded
def plot_cli(
    folders: List[Path] = typer.Argument(..., help="One or more analysis folders written by `ese analyze --out` (several: compared in one figure), or folders written by `ese convergence --out`."),
    out: Path = typer.Option(..., "--out", "-o", help="Figure file; the suffix picks the format: .pdf or .svg (vector, for papers) or .png."),
    kind: str = typer.Option("ese", "--kind", "-k", help=_KIND_HELP),
    vmax: Optional[float] = typer.Option(None, help="Fixed top of the SDpp colour scale (same units as the error), to compare figures made separately. Default: shared across the analyses given, at the largest 99.5th percentile."),
    budget: str = typer.Option("auto", help="Budget axis of the convergence plot: 'samples' (k x spp), 'seconds' (k x render time; the equal-time comparison), 'renders' (k), or 'auto' (seconds if every time is known, else samples, else renders)."),
    width: Optional[str] = typer.Option(None, help="Figure width: 'column' (3.4 in, one column of a two-column paper), 'double' (7 in) or inches. Default: per kind."),
    title: Optional[str] = typer.Option(None, help="Title of the ESE plot."),
    dpi: float = typer.Option(200, help="Resolution of PNG output (vector formats ignore it)."),
) -> None:
    """Draw figures of saved analyses, in the paper's style.

    Several folders are compared: their ensembles share one ESE axis, their
    convergence lines one log-log axis, their SDpp images one colour scale.

    Examples:

      ese plot pt-analysis mcmc-analysis -o ese.pdf

      ese plot pt-analysis mcmc-analysis --kind convergence --budget seconds -o equal-time.svg

      ese plot pt-analysis --kind all -o figs/pt.png

      ese plot conv-pt conv-bdpt -o convergence.pdf
    """
    for p in plot_files(folders, out, kind=kind, vmax=vmax, budget=budget, width=width, title=title, dpi=dpi):
        typer.echo(f"wrote {p}")
