"""The typer app; command modules register themselves on import."""

from __future__ import annotations

import importlib

import typer

__all__ = ["app", "render_app", "COMMAND_MODULES"]

app = typer.Typer(
    name="ese",
    help=(
        "Error Spectrum Ensembles for Monte Carlo light transport.\n\n"
        "Point it at a folder of many short, independent renders of one algorithm "
        "(the proxy algorithm) and a reference; it computes the expected MSE with a "
        "confidence interval, mean/std/SDpp images, error power spectra and the "
        "Error Spectrum Ensemble (Celarek et al., EGSR 2019), and gates renderer changes."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
render_app = typer.Typer(
    help="Write a render folder (reference.exr, renders/*.exr, per-render time and spp) that `ese analyze` reads as it is.",
    no_args_is_help=True,
)
app.add_typer(render_app, name="render")

#: Modules under ``ese_toolkit.cli`` that define commands, in help order.
COMMAND_MODULES = ("analyze", "demo", "check", "compare", "plot", "report", "render_toy", "render_mitsuba")

for _name in COMMAND_MODULES:
    try:
        importlib.import_module(f"{__package__}.{_name}")
    except ModuleNotFoundError as _exc:  # a command not written yet
        if _exc.name != f"{__package__}.{_name}":
            raise
