"""``ese render mitsuba``: independent short renders and a reference from Mitsuba 3."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ._common import guarded
from .app import render_app

__all__ = ["render_mitsuba_cli"]


@render_app.command("mitsuba")
@guarded
def render_mitsuba_cli(
    out: Path = typer.Option(..., "--out", "-o", help="Output folder. Gets reference.exr, renders/<integrator>_NNNN.exr with a .json sidecar each (time_s, spp), and mitsuba.json with the settings. `ese analyze OUT` reads it as it is."),
    scene: str = typer.Option("cbox", "--scene", help="'cbox' for Mitsuba's built-in Cornell box, or the path of a Mitsuba 3 XML scene (its integrator, film size and filter are replaced by the options here)."),
    integrator: str = typer.Option("path", "--integrator", "-i", help="path (path tracing with next-event estimation), ptracer (particle tracing from the lights), volpath (volumetric path tracing) or direct (direct light only). Compare algorithms by rendering each into its own folder."),
    max_depth: int = typer.Option(8, "--max-depth", help="Longest light path (Mitsuba's convention; -1: unlimited). Use the same value for algorithms you compare, or they converge to different images."),
    runs: int = typer.Option(32, "--runs", "-n", help="Number of independent short renders (the ensemble). More runs narrow the confidence interval of E[MSE] roughly as 1/sqrt(N)."),
    spp: int = typer.Option(1, "--spp", help="Samples per pixel of each short render (ptracer: light paths per film pixel)."),
    width: Optional[int] = typer.Option(None, "--width", help="Film width in pixels (default: the scene's; cbox: 64)."),
    height: Optional[int] = typer.Option(None, "--height", help="Film height in pixels (default: the scene's; cbox: same as width)."),
    seed: int = typer.Option(0, "--seed", help="Run k uses seed index SEED + k: the same seed reproduces the same images; render more runs later with --seed SEED+N."),
    reference_spp: Optional[int] = typer.Option(None, "--reference-spp", help="Samples per pixel of the reference (default max(4096, 256*spp)), rendered in chunks with their own seeds and averaged. Its own noise inflates every MSE by about spp/reference-spp."),
    reference: Optional[Path] = typer.Option(None, "--reference", help="Copy this converged image to OUT/reference.exr instead of rendering one."),
    variant: Optional[str] = typer.Option(None, "--variant", help="Mitsuba variant, e.g. scalar_rgb or llvm_ad_rgb (default: llvm_ad_rgb when its LLVM library works on this machine, else scalar_rgb)."),
    rfilter: str = typer.Option("box", "--rfilter", help="Reconstruction filter: 'box' (default) puts each sample in exactly one pixel, so pixels are independent and a path tracer's error spectrum is flat. Mitsuba's usual Gaussian splats samples over neighbours, which correlates pixels and tilts the error spectrum to low frequencies - an effect of the film, not of the algorithm. 'scene' keeps the scene's filter."),
    workers: Optional[int] = typer.Option(None, "--workers", "-j", help="Parallel worker processes, each rendering with one thread (default: all cores)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars and no summary line."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the renders in an existing OUT (without it, an OUT that already holds renders is an error)."),
) -> None:
    """Render N independent short runs of one Mitsuba 3 integrator, and a reference.

    The runs are the proxy algorithm of Celarek et al. (EGSR 2019): each has the
    same small budget and its own seed, so their mean MSE (E[MSE]) and error
    spectra describe the algorithm, not one lucky or unlucky image.

    Example: ese render mitsuba --integrator ptracer --runs 64 --spp 4 --out runs/ptracer
    """
    from ..render.mitsuba import render_mitsuba

    folder = render_mitsuba(
        out,
        scene=scene,
        integrator=integrator,
        max_depth=max_depth,
        runs=runs,
        spp=spp,
        width=width,
        height=height,
        seed=seed,
        reference_spp=reference_spp,
        reference=reference,
        variant=variant,
        rfilter=rfilter,
        workers=workers,
        progress=not quiet,
        overwrite=overwrite,
    )
    if not quiet:
        typer.echo(f"wrote {runs} renders and a reference to {folder}; next: ese analyze {folder} --out {folder}-analysis")
