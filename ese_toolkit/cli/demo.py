"""``ese demo``: the main job on the bundled toy scene, with no arguments."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional

import typer

from ._common import guarded
from .app import app

__all__ = ["demo_cli"]


@app.command("demo")
@guarded
def demo_cli(
    out: Path = typer.Option(Path("ese-demo"), "--out", "-o", help="Folder for the renders, analyses and report (a previous demo there is replaced)."),
    runs: int = typer.Option(300, help="Short independent renders per algorithm (the proxy algorithm's N)."),
    spp: int = typer.Option(1, help="Samples per pixel of each short render."),
    size: int = typer.Option(128, help="Image width and height in pixels."),
    seed: int = typer.Option(0, help="Base seed; each run gets its own random stream."),
    workers: Optional[int] = typer.Option(None, help="Processes. Default: all cores."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Render the toy scene with MC (pt) and MCMC (mcmc), analyse both, and compare.

    No renderer needed: the bundled C toy integrator has an exact reference.
    Writes OUT/pt and OUT/mcmc (render folders), OUT/analysis-pt and
    OUT/analysis-mcmc (what `ese analyze` writes), OUT/ese.png (both ensembles
    in one figure) and OUT/report.html (side by side), then prints the table of
    RMSE, s and t (the paper's caption numbers). MCMC's error sits at low
    frequencies (correlated pixels); MC's spectrum is flat.
    """
    from ..demo import run_demo

    start = time.perf_counter()
    res = run_demo(out, runs=runs, spp=spp, width=size, height=size, seed=seed, workers=workers, progress=not quiet and sys.stderr.isatty())
    typer.echo(f"ese demo: {runs} short renders each of pt and mcmc, {size}x{size}, {spp} spp  ({time.perf_counter() - start:.1f} s)")
    typer.echo("")
    typer.echo(f"  {'algorithm':<10} {'N':>5} {'RMSE':>10} {'s':>10} {'t (spp x time)':>16} {'E[MSE] 95% interval':>28} {'E[MSE] x t (MSE·s)':>19} {'low/high power':>15}")
    for _, r in res.table.iterrows():
        iv = f"[{r['low']:.3g}, {r['high']:.3g}]"
        typer.echo(f"  {r['algorithm']:<10} {r['n']:>5} {r['rmse']:>10.4g} {r['s']:>10.4g} {r['t']:>16} {iv:>28} {r['mse_x_mean_time']:>19.4g} {r['low_high_ratio']:>15.2f}")
    typer.echo("")
    typer.echo("  RMSE = sqrt(E[MSE]); s = std of per-render RMSE (raw MSE); E[MSE] x t: E[MSE] x mean render time, the equal-time figure;")
    typer.echo("  the spectra (and low/high power) are time-normalised: power x s.")
    typer.echo("  low/high power: mean error power below 0.05 over above 0.25 cycles/pixel (1 = flat).")
    typer.echo(f"  figure: {res.figure}")
    typer.echo(f"  report: {res.report.resolve()}")
