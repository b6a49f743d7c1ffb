"""``ese check``: the bias gate (exit 0 unbiased, 1 biased, 3 inconclusive, 2 bad input)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from ._common import (RENDERS_HELP, channels_option, ci_outputs, color_option, crop_option, layer_option, reference_channels_option,
                      reference_layer_option, dask_option, echo_err, guarded, input_transfer_option, parse_channels, parse_crop,
                      renders_argument, start_early, verdict_line, workers_option)
from .app import app

__all__ = ["check_cli"]

_HELP = """Test whether a set of renders is unbiased against a reference (the CI bias gate).

The renders' tile means are compared with the reference at several tile
sizes (1, 2, 4, 8, 16 pixels; --tile), each level at a Bonferroni share of
--alpha: a one-sample t-test (the reference taken as exact), or Welch's
t-test when the reference's own noise is known (--reference-std with
--reference-n, or --reference-runs). A tile is t-tested only where the
skewness pooled over its neighbourhood keeps the t-test's tail calibrated at
that level (Monte Carlo estimates are skewed); tiles no render varies in are
judged by a non-negativity bound (--max-value). A test of the whole-image
mean catches a small bias spread over every pixel.

\b
Verdicts: UNBIASED; BIASED (some level or the image test rejects);
INCONCLUSIVE (no rejection, but the data cannot support a calibrated test:
too few renders for the measured skewness, or regions no level can test;
the message says how many renders would settle it).
Measured false-alarm rates and power: docs/ci.md.

\b
Exit codes: 0 unbiased, 1 biased, 2 bad input, 3 inconclusive
(--inconclusive pass: exit 0 instead).
Writes to --out: p_map.exr (raw p-values of the reported level), p_adjusted.exr,
p_hist.png (histogram: flat when unbiased, and a -log10 p map) and
verdict.json (verdict, levels, p-values, reasons, messages).

Example: ese check toy-renders/renders --reference toy-renders/reference.exr
"""


@app.command("check", help=_HELP)
@guarded
def check_cli(
    renders: list[str] = typer.Argument(..., help=RENDERS_HELP),
    reference: Optional[Path] = typer.Option(None, "--reference", "-r", help="The reference image. Default: reference.exr beside renders/ (not needed with --reference-runs)."),
    reference_std: Optional[Path] = typer.Option(None, "--reference-std", help="Per-pixel standard deviation of the reference's samples (e.g. std.exr of `ese analyze`); enables Welch's t-test. Needs --reference-n."),
    reference_n: Optional[int] = typer.Option(None, "--reference-n", help="How many samples (runs) the reference averages; with --reference-std."),
    reference_runs: Optional[str] = typer.Option(None, "--reference-runs", help="A folder of independent reference runs: their mean is the reference and their variance enters Welch's t-test exactly."),
    reference_precision: Optional[float] = typer.Option(None, "--reference-precision", help="Relative precision of the reference: a difference within it x |reference| is never significant. Default: from its storage and spp, (S + 1) x 2^-24 for a float32 film summed over S spp (+ 2^-11 for half; S = 16384 assumed when unknown; 0 for float64). docs/ci.md."),
    reference_spp: Optional[float] = typer.Option(None, "--reference-spp", help="Samples per pixel of the reference. Default: its sidecar or header. Sets the default --reference-precision and the self-convergence floor the reference's own noise explains."),
    alpha: float = typer.Option(0.01, "--alpha", help="Chance that an unbiased set fails (the false-alarm rate of the gate)."),
    correction: str = typer.Option("sidak", "--correction", help="Multiple-testing correction: 'sidak' (familywise, default), 'bh' (Benjamini-Hochberg, false discovery rate) or 'bonferroni'."),
    test: str = typer.Option("auto", "--test", help="'auto' (Welch when the reference's variance is given, else t), 't' or 'welch'."),
    tile: str = typer.Option("auto", "--tile", help="'auto' (default): test tile levels 1, 2, 4, 8 and 16 pixels, each at a share of alpha; K: only KxK tiles; 1: per pixel only."),
    screen: bool = typer.Option(True, "--screen/--no-screen", help="t-test only tiles whose pooled skewness keeps the t-test calibrated (default). --no-screen tests every varying tile: the naive test, which false-alarms on skewed noise."),
    max_value: Optional[float] = typer.Option(None, "--max-value", help="Upper bound on pixel values, for judging constant regions darker than the reference. Default: the largest value seen in renders and reference."),
    inconclusive: str = typer.Option("fail", "--inconclusive", help="What an INCONCLUSIVE verdict exits with: 'fail' (default, exit 3) or 'pass' (exit 0)."),
    image_test: bool = typer.Option(True, "--image-test/--no-image-test", help="Also test the whole-image mean (catches a small bias spread over every pixel)."),
    color: str = color_option(),
    layer: Optional[str] = layer_option(),
    channels: Optional[str] = channels_option(),
    reference_layer: Optional[str] = reference_layer_option(),
    reference_channels: Optional[str] = reference_channels_option(),
    input_transfer: Optional[str] = input_transfer_option(),
    crop: Optional[str] = crop_option(),
    workers: Optional[int] = workers_option(),
    dask: Optional[str] = dask_option(),
    out: Path = typer.Option(Path("ese-check"), "--out", "-o", help="Output folder for the p-value map, the plot and verdict.json (created; never inside the input)."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the JSON verdict to this file."),
    junit: Optional[Path] = typer.Option(None, "--junit", help="Also write JUnit XML to this file: one testcase, the bias check (<failure> when biased, <skipped> when inconclusive with --inconclusive pass)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the verdict line."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Also print the per-level table (tiles tested, skewness, failing), coverage and every note."),
    sequential: bool = typer.Option(False, "--sequential", help="Each run into the same --out is one look at a growing render set, tested at its share of --alpha (alpha x 6/(pi^2 k^2) at look k), so re-checking after INCONCLUSIVE keeps the false-alarm rate at alpha. State: OUT/sequential.json. docs/ci.md, 'Sequential looks'."),
    spending: str = typer.Option("basel", "--spending", help="With --sequential: how alpha is spent over looks, 'basel' (alpha x 6/(pi^2 k^2), default) or 'geometric' (alpha / 2^k)."),
) -> None:
    from ..gates.result import check_output_folder

    renders = renders_argument(renders)
    _check_policy(inconclusive)
    for folder, what in ((out, "output folder"), *((f.parent, f"folder of {f}") for f in (json_path, junit) if f is not None)):
        check_output_folder(folder, inputs=(renders, reference_runs), what=what)  # before any work
    # fork the workers first, then import what the tests and the figure need while they read
    start_early(workers, dask, "scipy.special", "ese_toolkit.independence", "ese_toolkit.rates", "matplotlib.figure",
                "matplotlib.backends.backend_agg", "ese_toolkit.plots.layout", "ese_toolkit.plots.fork")
    plan = None
    if sequential:  # one look of a sequence: the level is this look's share of alpha (ese_toolkit.gates.sequential)
        from ..gates.sequential import begin_look

        settings = {"test": test, "correction": correction, "tile": tile, "screen": screen, "image_test": image_test, "max_value": max_value, "color": color,
                    "layer": layer, "channels": channels, "reference_layer": reference_layer, "reference_channels": reference_channels, "reference_n": reference_n,
                    "reference_precision": reference_precision, "reference_spp": reference_spp, "input_transfer": input_transfer}
        plan = begin_look(out, renders, gate="check", alpha=alpha, spending=spending, settings=settings, references=(reference, reference_std, reference_runs))
    from ..gates import check

    result = check(renders, reference, alpha=plan.alpha_look if plan is not None else alpha, correction=correction, test=test, reference_std=reference_std,
                   reference_n=reference_n, reference_runs=reference_runs, tile=_parse_tile(tile), screen=screen, image_test=image_test, max_value=max_value,
                   layer=layer, channels=parse_channels(channels), reference_layer=reference_layer, reference_channels=parse_channels(reference_channels),
                   color=color, reference_precision=reference_precision, reference_spp=reference_spp, progress=not quiet and sys.stderr.isatty(),
                   input_transfer=input_transfer, crop=parse_crop(crop), workers=workers, dask=dask)
    paths = result.save(out)
    ci_outputs(result, json_path=json_path, junit=junit, inconclusive=inconclusive)
    _report(result, paths, plan=plan, out=out, json_path=json_path, junit=junit, quiet=quiet, verbose=verbose)
    code = result.exit_code(inconclusive=inconclusive)
    if code:
        raise typer.Exit(code)


def _check_policy(inconclusive: str) -> None:
    from ..errors import InputError

    if inconclusive not in ("pass", "fail"):
        raise InputError(f"--inconclusive must be 'pass' or 'fail'; got {inconclusive!r}")


def _report(result, paths, *, plan, out: Path, json_path: Optional[Path], junit: Optional[Path], quiet: bool, verbose: bool) -> None:
    """The verdict line; unless ``quiet``, the look, the summary, the notes (``verbose``: all) and what was written."""
    typer.echo(verdict_line(result.verdict, result.messages[0]))
    look_line = None
    if plan is not None:
        from ..gates.sequential import finish_look

        look_line = finish_look(plan, out, result, verdict_paths=(paths["verdict"], json_path))[1]
    if quiet:
        return
    if look_line:
        typer.echo(f"  {look_line}")
    if not verbose:  # skipped renders are warnings, as analyze prints them (not part of the three lines)
        for m in result.messages[1:]:
            if m.startswith("skipped "):
                echo_err(f"ese: warning: {m}")
    typer.echo(f"  {result.summary_line()}")
    if verbose:
        for m in result.messages[1:]:
            typer.echo(f"  {m}")
    typer.echo(f"  wrote {paths['verdict'].parent}/ ({', '.join(p.name for p in paths.values())})" + _more(result, verbose, junit))


def _more(result, verbose: bool, junit: Optional[Path]) -> str:
    """The end of the last line: the JUnit file, skipped renders, and where the rest is."""
    tail = f", {junit}" if junit is not None else ""
    if result.skipped:
        tail += f"; {len(result.skipped)} render{'s' if len(result.skipped) != 1 else ''} skipped"
    return tail + ("" if verbose else "; --verbose for the per-level table")


def _parse_tile(text: str) -> int | str:
    from ..errors import InputError

    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise InputError(f"--tile must be 'auto' or a whole number of pixels; got {text!r}") from None
