"""``ese compare``: the regression gate (exit 1 when the candidate is worse or biased, 3 when inconclusive)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ._common import (channels_option, ci_outputs, color_option, crop_option, layer_option, reference_channels_option, reference_layer_option,
                      guarded, input_transfer_option, parse_channels, parse_crop, refuse_out_inside, set_argument, verdict_line,
                      workers_option)
from .app import app

__all__ = ["compare_cli"]

_HELP = """Compare a candidate renderer's runs against a baseline's (the CI regression gate).

BASELINE and CANDIDATE are each a folder of renders (analysed here) or a
folder written by `ese analyze --out` (so a baseline is analysed once and
reused). The ratio of expected MSEs, candidate/baseline, gets a studentized
bootstrap interval and one-sided test (each set resampled on its own, so
sets whose MSE distributions differ in shape are compared correctly). When a
set's MSE values are too skewed for its number of renders to trust the
verdict, the gate says "inconclusive" and how many renders would settle it.
Equal samples (metric E[MSE]) is the default when both sets' spp are known
and equal, or a set lacks render times; equal time (metric E[MSE] x mean
time, the inverse efficiency, with each render's MSE and time resampled
together) when the spp differ or are unknown and both sets know every
render's time, or with --equal-time. The time ratio is always reported on
its own ("timing measured in two runs"), with warnings when times spread
widely or come from two runs. Sides analysed against different references
(by pixel digest) are refused unless --allow-different-references. The
Error Spectrum Ensemble bands are compared band by band in low, mid and high
frequencies to say where the change is. With a reference the candidate is
also checked for bias (on its renders, re-read for a saved analysis); the
ratio test and the bias check then run at alpha/2 each.

\b
Verdicts: pass, regression, improvement, inconclusive.
Exit codes: 0 pass or improvement, 1 regression or biased candidate,
3 inconclusive (0 with --inconclusive pass), 2 bad input.

Example: ese compare baseline-analysis candidate-renders --reference ref.exr --json verdict.json
"""


@app.command("compare", help=_HELP)
@guarded
def compare_cli(
    baseline: str = typer.Argument(..., help="Baseline: a render folder, a quoted glob ('runs/*.exr') or a saved analysis folder (summary.json + radial.npz)."),
    candidate: str = typer.Argument(..., help="Candidate: a render folder, a quoted glob or a saved analysis folder."),
    reference: Optional[Path] = typer.Option(None, "--reference", "-r", help="Reference image: analyses render folders against it and checks the candidate for bias. Default: reference.exr beside renders/, else none (MSE then is variance around each set's mean)."),
    alpha: float = typer.Option(0.01, "--alpha", help="False-alarm level of the whole gate for an unchanged renderer (the ratio test and the bias check each get alpha/2)."),
    equal_time: Optional[bool] = typer.Option(None, "--equal-time/--equal-samples", help="Compare E[MSE] x mean render time (equal time) or E[MSE] (equal samples). Default: equal samples when both sets' spp are known and equal or a set lacks times; else equal time."),
    confidence: float = typer.Option(0.95, "--confidence", help="Coverage of the ratio's and the bands' intervals."),
    inconclusive: str = typer.Option("fail", "--inconclusive", help="'fail' (default: exit 3) or 'pass' (exit 0) when the gate cannot reach a calibrated verdict."),
    allow_different_references: bool = typer.Option(False, "--allow-different-references", help="Compare sets analysed against different references (by pixel digest) instead of refusing them (exit 2)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap and permutation resampling (results are reproducible)."),
    color: str = color_option(),
    layer: Optional[str] = layer_option(),
    channels: Optional[str] = channels_option(),
    reference_layer: Optional[str] = reference_layer_option(),
    reference_channels: Optional[str] = reference_channels_option(),
    workers: Optional[int] = workers_option(),
    input_transfer: Optional[str] = input_transfer_option(),
    crop: Optional[str] = crop_option(),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Write the verdict as JSON to this file."),
    save_dir: Optional[Path] = typer.Option(None, "--save-dir", help="When the gate fails, write the verdict, the band table and a plot here (for CI artifacts)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Always (pass or fail) write verdict.json (inputs, reference digest, toolkit version), bands.csv and report.html (both sides side by side, the band table and the bias check) to this folder (created; never inside an input)."),
    junit: Optional[Path] = typer.Option(None, "--junit", help="Also write JUnit XML to this file: testcases 'ratio test' and 'bias check' (<failure> when one fails, <skipped> when inconclusive with --inconclusive pass)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the verdict line."),
    sequential: bool = typer.Option(False, "--sequential", help="Each run into the same --out (or --save-dir) is one look at growing render sets (either side may grow), tested at its share of --alpha (alpha x 6/(pi^2 k^2) at look k), so re-comparing after INCONCLUSIVE keeps the false-alarm rate at alpha. Needs --out (or --save-dir): the state is OUT/sequential.json. docs/ci.md, 'Sequential looks'."),
    spending: str = typer.Option("basel", "--spending", help="With --sequential: how alpha is spent over looks, 'basel' (alpha x 6/(pi^2 k^2), default) or 'geometric' (alpha / 2^k)."),
) -> None:
    from ..gates import compare

    baseline, candidate = set_argument(baseline, what="BASELINE"), set_argument(candidate, what="CANDIDATE")
    if out is not None:
        refuse_out_inside(out, *(Path(side).resolve() for side in (baseline, candidate)))
    settings = {"equal_time": equal_time, "confidence": confidence, "seed": seed, "color": color, "layer": layer, "channels": channels,
                "reference_layer": reference_layer, "reference_channels": reference_channels, "input_transfer": input_transfer}
    seq = _begin_sequence(out if out is not None else save_dir, baseline, candidate, reference, alpha=alpha, spending=spending,
                          settings=settings) if sequential else None
    result = compare(baseline, candidate, reference=reference, alpha=seq[0].alpha_look if seq is not None else alpha, equal_time=equal_time,
                     confidence=confidence, seed=seed, color=color, layer=layer, channels=parse_channels(channels), reference_layer=reference_layer,
                     reference_channels=parse_channels(reference_channels), workers=workers, inconclusive=inconclusive,
                     allow_different_references=allow_different_references, save_dir=save_dir, input_transfer=input_transfer, crop=parse_crop(crop))
    ci_outputs(result, json_path=json_path, junit=junit, inconclusive=inconclusive)
    written = _write_out(result, out) if out is not None else []
    typer.echo(_head(result))
    if seq is not None:
        from ..gates.sequential import finish_look

        look_line = finish_look(seq[0], seq[1], result, verdict_paths=(json_path, out / "verdict.json" if out is not None else None))[1]
        if not quiet:
            typer.echo(f"  {look_line}")
    if not quiet:
        _details(result, [str(p) for p in (json_path, junit) if p is not None] + [str(p) for p in written])
    raise typer.Exit(result.exit_code())


def _begin_sequence(seq_dir: Optional[Path], baseline: str, candidate: str, reference: Optional[Path], *, alpha: float, spending: str,
                    settings: dict) -> tuple:
    """``(plan, folder)`` of one look of a sequence: the level is this look's share of alpha (:mod:`ese_toolkit.gates.sequential`)."""
    from ..errors import InputError
    from ..gates.sequential import begin_look

    if seq_dir is None:  # the looks are recorded in the folder compare always writes, else --save-dir
        raise InputError("--sequential needs --out DIR (or --save-dir DIR), the folder where the looks are recorded (DIR/sequential.json)")
    plan = begin_look(seq_dir, {"baseline": baseline, "candidate": candidate}, gate="compare", alpha=alpha, spending=spending,
                      settings=settings, references=(reference,))
    return plan, seq_dir


def _head(result) -> str:
    """The verdict line."""
    head = result.verdict.upper() + (" + BIASED CANDIDATE" if result.biased else "")
    if result.is_inconclusive and result.verdict != "inconclusive":
        head += " + INCONCLUSIVE BIAS CHECK"
    return verdict_line(result.verdict, result.messages[0], head=head)


def _details(result, files: list[str]) -> None:
    """The lines after the verdict: the metric of both sides, the messages, the mean power ratio per range, what was written."""
    typer.echo(f"  {result.metric}: baseline {result.baseline:.6g} ({result.n_baseline} renders), candidate {result.candidate:.6g} ({result.n_candidate} renders)")
    for m in result.messages[1:]:
        typer.echo(f"  {m}")
    mean = result.bands[result.bands["band"] == "mean"]
    typer.echo("  mean power ratio by frequency: " + ", ".join(f"{r.range} {r.ratio:.3g} [{r.low:.3g}, {r.high:.3g}]" for r in mean.itertuples()))
    if files:
        typer.echo(f"  wrote {', '.join(files)}")


def _write_out(result, out: Path) -> list[Path]:
    """verdict.json, bands.csv and report.html of ``result`` in ``out``."""
    from ..ci import write_compare_report

    out.mkdir(parents=True, exist_ok=True)
    verdict = result.write_json(out / "verdict.json")
    result.bands.to_csv(out / "bands.csv", index=False)
    return [verdict, out / "bands.csv", write_compare_report(result, out / "report.html")]
