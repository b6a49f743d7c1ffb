"""The typer app; command modules register themselves on import."""

from __future__ import annotations

import importlib

import sys

import typer
from typer.core import TyperCommand, TyperGroup

try:  # recent typer vendors click
    from typer._click import exceptions as _cx
    from typer._click import echo as _echo
except ImportError:  # older typer on top of click
    from click import echo as _echo
    from click import exceptions as _cx

__all__ = ["app", "render_app", "COMMAND_MODULES", "PlainUsage"]


class PlainUsage(TyperCommand):
    """Usage lines as man pages and ``--help`` of other tools write them: ``ese check [OPTIONS] RENDERS...``.

    typer 0.2x writes a required argument as ``{name}`` in lower case; here
    an argument is its upper-case name (its metavar), ``...`` when it takes
    several values, in ``[ ]`` when optional. Errors name it the same way
    (``Missing argument 'RENDERS'``).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for p in self.params:
            if p.param_type_name == "argument" and p.metavar is None:
                p.metavar = p.name.upper()

    def collect_usage_pieces(self, ctx) -> list[str]:
        rv = [self.options_metavar] if self.options_metavar else []
        for p in self.get_params(ctx):
            if p.param_type_name != "argument":
                rv.extend(p.get_usage_pieces(ctx))
                continue
            name = (p.metavar or p.name.upper()) + ("..." if p.nargs != 1 else "")
            rv.append(name if p.required else f"[{name}]")
        return rv


class _OneLineErrors(TyperGroup):
    """Usage errors (a bad option value, a missing argument) as one line, exit code 2."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            self._run(args, prog_name, complete_var, **extra)
        finally:
            _stop_workers()

    def _run(self, args, prog_name, complete_var, **extra):
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _cx.NoArgsIsHelpError as exc:
            # rich-formatted help is already printed when the error is made.
            if exc.format_message().strip():
                _echo(exc.format_message())
            sys.exit(0)
        except _cx.UsageError as exc:
            cmd = exc.ctx.command_path if exc.ctx is not None else "ese"
            msg = exc.format_message()
            if "unexpected extra argument" in msg:
                msg = _extra_arguments(exc.ctx, msg)
            _echo(f"ese: error: {msg} (see: {cmd} --help)", err=True)
            sys.exit(2)
        except typer.Abort:
            _echo("ese: interrupted", err=True)
            sys.exit(130)
        except typer.Exit as exc:
            sys.exit(exc.exit_code)
        sys.exit(rv if isinstance(rv, int) else 0)

def _extra_arguments(ctx, msg: str) -> str:
    """Typer's "unexpected extra argument(s)", with a hint that fits the command.

    A command that takes positional arguments most likely got an unquoted glob
    where one folder or glob is taken; one that takes none was given a value
    without its option name.
    """
    takes = ctx is not None and any(p.param_type_name == "argument" for p in ctx.command.params)
    if takes:
        return msg.split(" (")[0] + " (quote a glob, 'runs/*.exr', so the shell does not expand it)"
    return msg.split(" (")[0] + ": this command takes no positional arguments (an option name missing, e.g. --out?)"


def _stop_workers() -> None:
    """Stop the worker pool before the interpreter exits, from the main thread.

    Left to the interpreter's exit, the pool's manager thread can close its
    wake-up pipe while ``concurrent.futures`` writes to it (Python 3.11),
    printing ``Exception ignored in ... OSError: [Errno 9] Bad file
    descriptor`` after a command that stopped early (an output folder inside
    the input refused while the workers were still starting).
    """
    parallel = sys.modules.get("ese_toolkit.parallel")
    if parallel is not None:
        parallel.shutdown()


app = typer.Typer(
    name="ese",
    cls=_OneLineErrors,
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
    cls=_OneLineErrors,
    help="Write a render folder (reference.exr, renders/*.exr, per-render time and spp) that `ese analyze` reads as it is.",
    no_args_is_help=True,
)
app.add_typer(render_app, name="render")


def _print_version(value: bool) -> None:
    if value:
        from .. import __version__

        _echo(f"ese-toolkit {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", "-V", is_eager=True, callback=_print_version, help="Print the toolkit's version and exit."),
) -> None:
    """Error Spectrum Ensembles for Monte Carlo light transport."""

#: Modules under ``ese_toolkit.cli`` that define commands, in help order.
COMMAND_MODULES = ("analyze", "demo", "check", "compare", "convergence", "plot", "report", "render_toy", "render_mitsuba")

for _name in COMMAND_MODULES:
    try:
        importlib.import_module(f"{__package__}.{_name}")
    except ModuleNotFoundError as _exc:  # a command not written yet
        if _exc.name != f"{__package__}.{_name}":
            raise

for _typer in (app, render_app):  # every command's usage line in the plain form (PlainUsage)
    for _info in _typer.registered_commands:
        if _info.cls in (None, TyperCommand):
            _info.cls = PlainUsage
