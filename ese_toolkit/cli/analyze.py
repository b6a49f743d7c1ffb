"""``ese analyze``: every number of the method for one render folder."""

from __future__ import annotations

import contextlib
import shutil
import sys
import warnings
from functools import partial
from pathlib import Path
from typing import Optional

import typer

from ._common import (RENDERS_HELP, channels_option, cli_read_spec, color_option, crop_option, dask_option, echo_err, guarded,
                      input_transfer_option, layer_option, reference_channels_option, reference_layer_option, renders_argument, start_early,
                      verdict_line, workers_option)
from .app import app

__all__ = ["analyze_cli", "parse_borders", "print_summary"]


def parse_borders(text: str) -> tuple[float, ...]:
    from ..errors import InputError

    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--borders must be comma-separated percentiles like 10,20,50,80,90; got {text!r}") from None


def print_summary(result, out: Path | None = None) -> None:
    """One readable block: E[MSE] (raw) with its interval, RMSE, s, E[MSE] x mean time with its unit, the spectra's units, skipped files."""
    e = result.expected_mse
    typer.echo(f"{result.name}: {result.n} renders, {result.width}x{result.height}, {result.options.get('convention')} spectra, {result.options.get('color')}")
    typer.echo(f"  E[MSE] = {e.value:.6g}   {e.confidence:.0%} interval [{e.low:.6g}, {e.high:.6g}]  (raw MSE, mean over renders; {e.method})")
    if not e.reliable:
        typer.echo(f"  warning: {e.note}")
    typer.echo(f"  RMSE = {result.rmse:.6g}   s = {result.rmse_sd:.6g}   caption: {result.caption}")
    b2, var = result.bias_variance
    typer.echo(f"  bias\u00b2 = {b2.value:.4g}   {b2.confidence:.0%} interval [{b2.low:.4g}, {b2.high:.4g}]   variance = {var:.4g}   "
               "(E[MSE] = bias\u00b2 + variance; bias\u00b2 = mean (mean - reference)\u00b2 - s\u00b2/N, variance = mean s\u00b2; t interval, U-statistic variance)")
    t = result.mse_x_mean_time
    if t is not None:
        typer.echo(f"  E[MSE] x mean time = {t.value:.6g} MSE\u00b7s   {t.confidence:.0%} interval [{t.low:.6g}, {t.high:.6g}]  "
                   f"(mean time {result.mean_time_s:.4g} s; efficiency 1/(E[MSE] t) = {result.efficiency:.4g} 1/(MSE\u00b7s); "
                   "interval over the (MSE, time) pairs)")
    if result.options.get("time_normalized"):
        typer.echo(f"  spectra, ESE, SDpp and error images time-normalised by sqrt({result.spectrum_scale:.4g} s): power x s, SDpp x sqrt(s) "
                   "(--no-time-normalize: raw)")
    if result.skipped:
        typer.echo(f"  skipped {len(result.skipped)} file(s); reasons in summary.json")
    if out is not None:
        typer.echo(f"  wrote {out}/ (summary.json, renders.csv, ese.csv, radial.npz, mean/std/sdpp.exr, report.html)")


def _with_check(read):
    """``analyze`` that also returns the bias check of the same decode (:func:`ese_toolkit.gates.candidate.analyze_with_check`)."""
    from ..gates.candidate import analyze_with_check

    return partial(analyze_with_check, **read.options())


def _report_check(checked, folder: Path, *, quiet: bool) -> None:
    """Save the bias check beside the analysis, print its verdict line (and summary), exit with its code."""
    paths = checked.save(folder)
    typer.echo(verdict_line(checked.verdict, checked.messages[0]))
    if not quiet:
        typer.echo(f"  {checked.summary_line()}")
        typer.echo(f"  wrote {folder}/ ({', '.join(p.name for p in paths.values())})")
    code = checked.exit_code()
    if code:
        raise typer.Exit(code)


@contextlib.contextmanager
def _drop_new_cache_on_error(out: Path, new_out: bool, errors: type):
    """A run that fails on bad input leaves no folder it created (an interrupted one keeps its cache)."""
    try:
        yield
    except errors:
        if new_out:
            shutil.rmtree(out / ".ese-cache", ignore_errors=True)
            with contextlib.suppress(OSError):
                out.rmdir()
        raise


@app.command("analyze")
@guarded
def analyze_cli(
    renders: list[str] = typer.Argument(..., help=RENDERS_HELP),
    reference: Optional[Path] = typer.Option(None, "--reference", "-r", help="The converged reference image. Default: reference.exr beside renders/, else the mean of the renders (reference-less, two passes)."),
    out: Path = typer.Option(Path("ese-analysis"), "--out", "-o", help="Output folder (created). Never inside the input folder."),
    convention: str = typer.Option("normalized", help="Spectrum convention: 'normalized' (|FFT|^2/(HW), flat at sigma^2 for white noise, any aspect) or 'paper' (Celarek et al. 2019: square crop, unnormalised, polar resampling)."),
    color: str = color_option(),
    relative: Optional[str] = typer.Option(None, help="Relative error: 'paper' (e/(Y_ref+1e-3)), 'simpleimageio' (d^2/(r^2+0.01)) or 'pbrt' (d^2/(r+0.01)^2). Default: absolute error."),
    time_normalize: Optional[bool] = typer.Option(None, "--time-normalize/--no-time-normalize", help="Multiply the errors of the spectra, ESE, SDpp and error images by sqrt(mean render time) (power x s: the paper's equal-time figures). E[MSE], RMSE and renders.csv mse stay raw; E[MSE] x mean time (MSE·s) is printed beside them whenever every render's time is known. Default: on when every render's time is known."),
    borders: str = typer.Option("10,20,50,80,90", help="Percentile borders of the ensemble bands."),
    confidence: float = typer.Option(0.95, help="Coverage of the E[MSE] interval."),
    interval: str = typer.Option("bootstrap-t", help="E[MSE] interval: 'bootstrap-t' (studentized; holds up on heavy-tailed MSE), 'bca', 'percentile' or 'normal'."),
    workers: Optional[int] = workers_option(),
    dask: Optional[str] = dask_option(),
    cache: bool = typer.Option(True, "--cache/--no-cache", help="Keep the run's state in OUT/.ese-cache (written every few seconds and at the end), so an interrupted run resumes and renders added later are folded in without recomputing the rest. A changed option, or a changed or inserted file, recomputes from where it takes effect."),
    fresh: bool = typer.Option(False, "--fresh", help="Ignore what the cache holds and recompute everything (the cache is rewritten)."),
    layer: Optional[str] = layer_option(),
    channels: Optional[str] = channels_option(),
    reference_layer: Optional[str] = reference_layer_option(),
    reference_channels: Optional[str] = reference_channels_option(),
    input_transfer: Optional[str] = input_transfer_option(),
    crop: Optional[str] = crop_option(),
    name: Optional[str] = typer.Option(None, help="Label in plots and tables. Default: the renderer and integrator from the metadata, else parent/child of the renders' folder."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Write PNG figures and embed them in report.html. --no-plots: no figures at all (report.html has the tables), the fastest run for CI."),
    check: bool = typer.Option(False, "--check", help="Also run `ese check`'s bias gate (its defaults: alpha 0.01) on the same decode of the renders, at almost no extra cost: OUT/check/ gets verdict.json, the maps and the figure, and the command exits with check's code (0 unbiased, 1 biased, 3 inconclusive). Needs a reference."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary."),
) -> None:
    """Analyse many short independent renders of one algorithm against a reference.

    Computes per-render MSE, E[MSE] with a named confidence interval, RMSE and s
    (the paper's caption numbers, raw MSE), E[MSE] x mean time (MSE·s) when
    every render's time is known, mean/std/SDpp images, error power spectra with
    radial averages, and the Error Spectrum Ensemble bands. Broken files are
    skipped and named with their reason.

    Example: ese analyze toy-renders --out toy-analysis
    """
    from ..analysis import SkipWarning, analyze
    from ..analysis.layout import LayoutWarning
    from ..independence import IndependenceWarning
    from ..errors import EseError

    renders = renders_argument(renders)
    read = cli_read_spec(layer=layer, channels=channels, reference_layer=reference_layer, reference_channels=reference_channels, color=color,
                         crop=crop, input_transfer=input_transfer)
    # fork the workers first, then import what the outputs need while they run
    start_early(workers, dask, *(("matplotlib.figure", "matplotlib.backends.backend_agg", "ese_toolkit.plots") if plots else ()),
                "ese_toolkit.report", "scipy.special")  # scipy.special: summary.json's bias2 interval (Analysis.bias_variance)

    new_out = not out.exists()
    with warnings.catch_warnings(record=True) as caught, _drop_new_cache_on_error(out, new_out, EseError):
        for category in (SkipWarning, LayoutWarning, IndependenceWarning):
            warnings.simplefilter("always", category)
        run = _with_check(read) if check else partial(analyze, read=read)
        result = run(renders, reference, convention=convention, relative=relative if relative is not None else False,
                         time_normalize=time_normalize, borders=parse_borders(borders), confidence=confidence, interval=interval, workers=workers,
                         dask=dask, name=name, progress=not quiet and sys.stderr.isatty(), cache_dir=(out / ".ese-cache") if cache else None,
                         fresh=fresh)
    result, checked = result if check else (result, None)
    for w in caught:
        if issubclass(w.category, (SkipWarning, LayoutWarning, IndependenceWarning)):
            echo_err(f"ese: warning: {w.message}")
    c = result.options.get("cache")
    if c and c.get("reused") and not quiet:  # a first run reuses nothing: nothing to say
        echo_err(f"ese: reused {c['reused']} of {c['total']} renders from the cache ({c['dir']})")
    result.save(out, plots=plots)
    if not quiet:
        print_summary(result, out)
    if checked is not None:
        _report_check(checked, out / "check", quiet=quiet)
