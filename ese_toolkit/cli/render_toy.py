"""`ese render toy`: render a folder of short toy renders and the exact reference."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ._common import guarded
from .app import render_app

__all__ = ["render_toy_cli"]

_HELP = """Render N independent short renders of the built-in toy scene, plus its exact reference.

The toy scene is a 2D image whose pixels are integrals over a 4D primary
sample space (pixel position and two "bounce" variables) with a closed-form
solution: smooth diffuse light plus a bright, narrow caustic that uniform
sampling finds rarely, so a path tracer shows fireflies. The reference is
computed exactly, not rendered. Rendering is C code, fast enough to make
thousands of renders in seconds.

\b
Algorithms (--algorithm):
  pt        Monte Carlo with uniform samples, like a path tracer: unbiased,
            independent pixels (flat error spectrum), fireflies.
  is        Monte Carlo that importance samples the caustic lobe: unbiased,
            lower variance than pt in every pixel.
  mcmc      Metropolis-Hastings over the whole image (PSSMLT, Kelemen et al.
            2002), normalised by an independent estimate of the image
            integral: error correlated across pixels (more low frequencies).
  pt-clamp  pt with each sample clamped: fewer fireflies but biased; use it
            to see `ese check` fail.

\b
Folder layout written to --out:
  OUT/reference.exr               the exact reference
  OUT/renders/<alg>_0000.exr      run 0 (header: ese_time_s, ese_spp)
  OUT/renders/<alg>_0000.json     its render time and spp: {"time_s", "spp"}
  ...

`ese analyze OUT` reads this folder as it is. Each run k uses its own seed
derived from --seed and k, so the same command always writes the same images
and folders with different --seed share no run.
"""


@render_app.command("toy", help=_HELP, no_args_is_help=False)
@guarded
def render_toy_cli(
    algorithm: str = typer.Option(
        "pt", "--algorithm", "-a", help="Algorithm: pt, is, mcmc or pt-clamp (see above)."
    ),
    runs: int = typer.Option(
        64, "--runs", "-n", help="Number of independent short renders (the proxy algorithm's N). More runs, tighter intervals."
    ),
    spp: int = typer.Option(
        1, "--spp", help="Samples per pixel of each render (mcmc: mutations per pixel). The budget of one short render."
    ),
    width: int = typer.Option(128, "--width", help="Image width in pixels."),
    height: int = typer.Option(128, "--height", help="Image height in pixels."),
    seed: int = typer.Option(0, "--seed", help="Base seed (an integer >= 0); run k renders with a seed derived from it and k."),
    out: Path = typer.Option(
        Path("toy-renders"), "--out", "-o", help="Output folder; created if missing. Must not already hold renders unless --overwrite."
    ),
    workers: Optional[int] = typer.Option(
        None, "--workers", "-j", help="Processes rendering in parallel (default: all cores; 1: no subprocesses)."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary line."),
    overwrite: bool = typer.Option(
        False,
        "--overwrite",
        help="Replace an earlier toy folder at --out (its reference and toy-named renders). Other files are never removed.",
    ),
) -> None:
    from ..render.toy import render_folder

    folder = render_folder(
        out,
        algorithm=algorithm,
        runs=runs,
        spp=spp,
        width=width,
        height=height,
        seed=seed,
        workers=workers,
        progress=not quiet,
        overwrite=overwrite,
    )
    if not quiet:
        typer.echo(
            f"wrote {runs} {algorithm} renders ({width}x{height}, {spp} spp) and reference.exr to {folder}; "
            f"next: ese analyze {folder} --out {folder}-analysis"
        )
