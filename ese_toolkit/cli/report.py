"""``ese report``: one self-contained HTML page for one or more saved analyses."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ._common import guarded
from .app import app

__all__ = ["report_cli"]


@app.command("report")
@guarded
def report_cli(
    folders: List[Path] = typer.Argument(..., help="One or more analysis folders written by `ese analyze --out` (several are shown side by side), and/or folders written by `ese convergence --out` (their rates, sets and figure)."),
    out: Path = typer.Option(Path("report.html"), "--out", "-o", help="The HTML file to write. It is self-contained (figures embedded, no network requests): mail it, attach it to a CI run."),
    title: Optional[str] = typer.Option(None, help="Page heading. Default: the analyses' names."),
    svg: bool = typer.Option(False, "--svg/--png", help="Embed figures as SVG (vector, sharp when zoomed, larger file) instead of PNG."),
    dpi: float = typer.Option(150, help="Resolution of embedded PNG figures."),
) -> None:
    """Write an HTML report: summary table (N, E[MSE] with interval and method, bias² and variance, RMSE, s, t),
    the thumbnails, ESE, convergence, bias, MSE, SDpp, error-image and spectrum figures, skipped files and provenance;
    for convergence folders their rates, sets and figure.

    Examples: ese report pt-analysis mcmc-analysis -o compare.html; ese report conv-pt -o convergence.html
    """
    from ..analysis import load
    from ..rates import load_convergence
    from ..report import write_report
    from .plot import is_convergence_folder

    kinds = [is_convergence_folder(f) for f in folders]
    conv = [load_convergence(f) for f, c in zip(folders, kinds) if c]
    analyses = [load(f) for f, c in zip(folders, kinds) if not c]
    assets = folders[0] if len(analyses) == 1 and len(folders) == 1 and not svg else None
    p = write_report(analyses, out, convergence=conv, assets=assets, title=title, figure_format="svg" if svg else "png", dpi=dpi)
    typer.echo(f"wrote {p}")
