"""``ese convergence``: rates with intervals, by band, self-convergence and the proxy's prediction checked."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ._common import (channels_option, color_option, crop_option, layer_option,
                      dask_option, guarded, input_transfer_option, parse_channels, parse_crop, refuse_out_inside, set_argument,
                      workers_option)
from .app import app

__all__ = ["convergence_cli"]

_HELP = """Measure how one algorithm converges, from render sets at increasing budgets.

Each SET is a render folder (analysed here) or a saved analysis (`ese analyze
--out`) of one algorithm on one scene, e.g. runs_spp1 runs_spp4 runs_spp16
runs_spp64. It fits E[MSE] = C b^-beta on log-log axes (weighted least
squares), gives beta a bootstrap confidence interval (renders resampled
within sets) and the p-value of beta = 1, the rate of unbiased Monte Carlo;
the same fit per frequency band; checks the proxy's prediction from the
smallest set against every larger one (measured/predicted with interval); and
measures the largest set's self-convergence E[MSE_k] = b^2 + v/k.

\b
Writes OUT/convergence.json, OUT/convergence.csv and the plots; --with DIR
draws an earlier result (another algorithm) in the same figure.
Exit codes: 0 done, 2 bad input.

Example: ese convergence runs_spp1 runs_spp4 runs_spp16 runs_spp64 --reference ref.exr --out conv
"""


def _parse_budgets(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        from ..errors import InputError

        raise InputError(f"--budgets must be numbers separated by commas, like 1,4,16,64; got {text!r}") from None


@app.command("convergence", help=_HELP)
@guarded
def convergence_cli(
    sets: list[str] = typer.Argument(..., metavar="SET", help="Two or more render folders (or quoted globs) or saved analyses, one per budget. A SET is never a list of files: quote a glob."),
    reference: Optional[Path] = typer.Option(None, "--reference", "-r", help="Reference image of every set. Default: each set's reference.exr."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (convergence.json, convergence.csv, plots)."),
    budget: Optional[str] = typer.Option(None, "--budget", help="Budget axis: 'spp' or 'time' (mean per set, from the render metadata). Default: spp when known, else time."),
    budgets: Optional[str] = typer.Option(None, "--budgets", help="Explicit budgets, one per set, e.g. 1,4,16,64 (when the metadata has none)."),
    confidence: float = typer.Option(0.95, "--confidence", help="Coverage of every interval."),
    method: str = typer.Option("bootstrap-t", "--method", help="Bootstrap interval: 'bootstrap-t' or 'percentile'."),
    n_boot: int = typer.Option(2000, "--boot", help="Bootstrap replicates."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap (results are reproducible)."),
    self_check: bool = typer.Option(True, "--self/--no-self", help="Self-convergence of the largest set (a second pass over its renders)."),
    color: str = color_option(),
    layer: Optional[str] = layer_option(),
    channels: Optional[str] = channels_option(),
    workers: Optional[int] = workers_option(),
    dask: Optional[str] = dask_option(),
    input_transfer: Optional[str] = input_transfer_option(),
    crop: Optional[str] = crop_option(),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Write the figures."),
    others: Optional[list[Path]] = typer.Option(None, "--with", help="A folder written by an earlier `ese convergence --out` (another algorithm) to draw in the same figure; repeatable."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the rate line."),
) -> None:
    from ..rates import convergence, load_convergence

    sets = [set_argument(s, what="each SET") for s in sets]
    earlier = [load_convergence(p) for p in others or ()]
    refuse_out_inside(out, *sets)  # before the work
    result = convergence(
        sets,
        reference=reference,
        budget=budget,
        budgets=_parse_budgets(budgets),
        confidence=confidence,
        method=method,
        n_boot=n_boot,
        seed=seed,
        self_check=self_check,
        color=color,
        layer=layer,
        channels=parse_channels(channels),
        workers=workers,
        dask=dask,
        input_transfer=input_transfer,
        crop=parse_crop(crop),
    )
    result.save(out, plots=plots, others=earlier)
    msgs = result.messages
    typer.echo(msgs[0])
    if quiet:
        return
    for s in result.sets:
        ratio = "" if s.ratio is None else f", measured/predicted {s.ratio:.3g} [{s.ratio_low:.3g}, {s.ratio_high:.3g}]"
        typer.echo(f"  {result.budget_axis} {s.budget:g}: E[MSE] {s.expected_mse:.4g} [{s.low:.4g}, {s.high:.4g}] ({s.n} renders){ratio}")
    typer.echo("  beta by band: " + ", ".join(f"{b.band} {b.beta:.3f} [{b.low:.3f}, {b.high:.3f}]" for b in result.bands))
    for m in msgs[1:]:
        typer.echo(f"  {m}")
    typer.echo(f"  wrote {out}")
