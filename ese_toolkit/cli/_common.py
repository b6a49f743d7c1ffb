"""What every command shares: turning user errors into one line and exit code 2."""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer

__all__ = ["guarded", "fail", "echo_err", "parse_channels", "input_transfer_option", "INPUT_TRANSFER_HELP", "ci_outputs",
           "renders_argument", "set_argument", "RENDERS_HELP", "cli_wording", "crop_option", "CROP_HELP", "parse_crop", "workers_option", "dask_option", "WORKERS_HELP", "DASK_HELP",
           "COLOR_HELP", "LAYER_HELP", "CHANNELS_HELP", "REFERENCE_LAYER_HELP", "REFERENCE_CHANNELS_HELP", "color_option", "layer_option",
           "channels_option", "reference_layer_option", "reference_channels_option", "cli_read_spec", "start_early", "verdict_line", "refuse_out_inside"]

F = TypeVar("F", bound=Callable[..., Any])


def echo_err(message: str) -> None:
    typer.echo(message, err=True)


def fail(message: str, code: int = 2) -> None:
    """Print ``ese: error: message`` to stderr and exit with ``code``."""
    echo_err(f"ese: error: {message}")
    raise typer.Exit(code)


def guarded(func: F) -> F:
    """Run a command body; user errors become one line on stderr and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from ..errors import EseError

        try:
            return func(*args, **kwargs)
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except KeyboardInterrupt:
            echo_err("ese: interrupted")
            raise typer.Exit(130) from None
        except EseError as exc:
            fail(cli_wording(str(exc)))
        except (ValueError, TypeError) as exc:
            # Argument errors raised by the library's shared checks.
            fail(cli_wording(str(exc)))
        except OSError as exc:
            fail(f"{exc.strerror or exc}: {exc.filename}" if getattr(exc, "filename", None) else str(exc))

    return wrapper  # type: ignore[return-value]


def _command_options() -> dict[str, str]:
    """Parameter name -> its long option (``workers`` -> ``--workers``) of the running command; ``{}`` outside one."""
    try:
        from typer._click.globals import get_current_context
    except ImportError:  # older typer on top of click
        from click import get_current_context

    ctx = get_current_context(silent=True)
    if ctx is None:
        return {}
    return {p.name: p.opts[0] for p in ctx.command.params if p.param_type_name == "option" and p.opts and p.opts[0].startswith("--")}


def cli_wording(message: str, options: dict[str, str] | None = None) -> str:
    """A library message in the command's words: parameter names as their options, no ``None``.

    A name with an underscore, or any name that starts the message before
    ``must``, becomes its option; ``must be A, B or None`` becomes ``must be
    A or B`` (leaving an option out is how a user says None).

    Examples
    --------
    >>> opts = {"workers": "--workers", "reference_runs": "--reference-runs", "tile": "--tile"}
    >>> cli_wording("workers must be a positive integer or None; got 0", opts)
    '--workers must be a positive integer; got 0'
    >>> cli_wording("tile must be a positive integer, 'auto' or None; got -1", opts)
    "--tile must be a positive integer or 'auto'; got -1"
    >>> cli_wording("no reference: give one (or reference_runs); none was found beside the renders", opts)
    'no reference: give --reference (or --reference-runs); none was found beside the renders'
    """
    opts = _command_options() if options is None else options
    head = re.match(r"([a-z][a-z0-9_]*) must\b", message)
    if head and head.group(1) in opts:
        message = opts[head.group(1)] + message[len(head.group(1)):]
    for name, opt in opts.items():
        if "_" in name:
            message = re.sub(rf"(?<![-\w]){re.escape(name)}(?!\w)", opt, message)
    message = message.replace("give one (or --reference-runs)", "give --reference (or --reference-runs)")

    def _no_none(m: re.Match) -> str:
        items = m.group(1)
        return "must be " + (" or ".join(items.rsplit(", ", 1)) if ", " in items else items) + m.group(2)

    return re.sub(r"must be ([^;]*?) or None(;|$)", _no_none, message)


def parse_channels(text: str | None) -> tuple[str, ...] | None:
    """``"R,G,B"`` -> ``("R", "G", "B")``."""
    if text is None:
        return None
    parts = tuple(p.strip() for p in text.split(",") if p.strip())
    if not parts:
        from ..errors import InputError

        raise InputError(f"--channels must list channel names like R,G,B; got {text!r}")
    return parts


#: Help of ``--input-transfer`` (analyze, check, compare, convergence; :mod:`ese_toolkit.io.transfer`).
INPUT_TRANSFER_HELP = (
    "How 8-bit or sRGB files (PNG, JPEG, 8-bit TIFF) are decoded: 'srgb' (the sRGB curve, to linear) or 'linear' "
    "(the values are linear as stored). Default: such files are refused, since the method needs linear radiance. "
    "Float files (EXR, PFM, HDR) are never transformed."
)


def input_transfer_option() -> Any:
    """The ``--input-transfer`` option every command that reads renders shares."""
    return typer.Option(None, "--input-transfer", help=INPUT_TRANSFER_HELP)


def ci_outputs(result: Any, *, json_path: Any = None, junit: Any = None, inconclusive: str = "fail") -> None:
    """Write ``--json FILE`` and ``--junit FILE``, and append the job summary when ``$GITHUB_STEP_SUMMARY`` is set (:mod:`ese_toolkit.ci`)."""
    from ..ci import append_step_summary, write_junit

    if json_path is not None:
        result.write_json(json_path)  # makes its folder
    if junit is not None:
        write_junit(result, junit, inconclusive=inconclusive)
    append_step_summary(result, inconclusive=inconclusive)


#: Help of the RENDERS argument of ``analyze`` and ``check``.
RENDERS_HELP = (
    "A folder of renders (image files, sorted by name), render files (so an unquoted glob such as runs/*.exr works: exactly "
    "those files are read), a quoted glob such as 'runs/*.exr', or a folder written by `ese render` (reference.exr + renders/)."
)


def renders_argument(values: list[str]) -> str | list[str]:
    """RENDERS as the library takes it: one folder or glob as it is, several files as their list.

    Several arguments must all be files (what the shell makes of an unquoted
    glob); a folder among them is refused with one line.
    """
    from ..errors import InputError

    if len(values) == 1:
        return values[0]
    folders = [v for v in values if Path(v).is_dir()]
    if folders:
        raise InputError(f"RENDERS is one folder (or glob), or a list of render files; got {len(values)} arguments with the folder {folders[0]}")
    return list(values)


def set_argument(value: str, *, what: str) -> str:
    """A SET/BASELINE/CANDIDATE argument: a folder or a quoted glob, never one file (an unquoted glob the shell expanded)."""
    from ..errors import InputError

    p = Path(value)
    if p.is_file():
        raise InputError(f"{what} is a folder or a quoted glob; got the file {value} (quote a glob, 'runs/*.exr', so the shell does not expand it)")
    return value


#: Help of ``--workers`` (analyze, check, convergence: the stream's executor, :mod:`ese_toolkit.parallel`).
WORKERS_HELP = (
    "Local worker processes that decode and reduce renders in parallel (with --dask local: the cluster's processes). "
    "Default: all cores. The numbers do not depend on it."
)
#: Help of ``--dask`` (analyze, check, convergence; :mod:`ese_toolkit.dask_backend`).
DASK_HELP = (
    "Run on Dask: 'local' (a LocalCluster of --workers processes) or the address of a running scheduler, tcp://host:8786 "
    "(its workers need ese-toolkit and the renders on a shared path). Needs the dask extra: pip install 'ese-toolkit\\[dask]'."
)


def workers_option() -> Any:
    """The ``--workers`` option every command that streams renders shares."""
    return typer.Option(None, "--workers", help=WORKERS_HELP)


def dask_option() -> Any:
    """The ``--dask`` option every command that streams renders shares."""
    return typer.Option(None, "--dask", help=DASK_HELP)


#: Help of ``--crop`` (analyze, check, compare, convergence; :mod:`ese_toolkit.analysis.crop`).
CROP_HELP = (
    "Analyse only the region X,Y,W,H, in pixels of the data window (X, Y from its top-left pixel; W x H the size), "
    "e.g. 4,2,16,12: every render and the reference are read of it, and it is recorded in the outputs. Default: the whole image."
)


def crop_option() -> Any:
    """The ``--crop X,Y,W,H`` option every command that reads renders shares."""
    return typer.Option(None, "--crop", metavar="X,Y,W,H", help=CROP_HELP)


def parse_crop(text: str | None) -> tuple[int, int, int, int] | None:
    """``--crop "4,2,16,12"`` -> ``(4, 2, 16, 12)`` (:func:`ese_toolkit.analysis.crop.parse_crop`)."""
    from ..analysis.crop import parse_crop as parse

    return parse(text)


#: Help of ``--color`` (analyze, check, compare, convergence; :data:`ese_toolkit.color.COLOR_MODES`).
COLOR_HELP = (
    "'luminance' (Y = 0.212671 R + 0.715160 G + 0.072169 B, the paper's: one value per pixel) or 'rgb' (every channel on its own: "
    "the squared error averaged over them; check tests each pixel and channel)."
)
#: Help of ``--layer`` (analyze, check, compare, convergence; ``docs/inputs.md``).
LAYER_HELP = "EXR layer or part to read, e.g. 'ViewLayer.Combined'. Default: unprefixed R,G,B (or Y), else the only RGB layer."
#: Help of ``--channels``.
CHANNELS_HELP = (
    "Channels within the layer, e.g. 'R,G,B' or 'Y'. Luminance mode needs R,G,B or one channel; --color rgb uses every channel given."
)
#: Help of ``--reference-layer`` (analyze, check, compare).
REFERENCE_LAYER_HELP = "Layer of the reference. Default: the renders' --layer, else the reference's only R,G,B layer."
#: Help of ``--reference-channels`` (analyze, check, compare).
REFERENCE_CHANNELS_HELP = "Channels of the reference. Default: the renders' channels."


def color_option() -> Any:
    """The ``--color`` option every command that reads renders shares."""
    return typer.Option("luminance", "--color", help=COLOR_HELP)


def layer_option() -> Any:
    """The ``--layer`` option every command that reads renders shares."""
    return typer.Option(None, "--layer", help=LAYER_HELP)


def channels_option() -> Any:
    """The ``--channels`` option every command that reads renders shares."""
    return typer.Option(None, "--channels", help=CHANNELS_HELP)


def reference_layer_option() -> Any:
    """The ``--reference-layer`` option of the commands that read a reference image."""
    return typer.Option(None, "--reference-layer", help=REFERENCE_LAYER_HELP)


def reference_channels_option() -> Any:
    """The ``--reference-channels`` option of the commands that read a reference image."""
    return typer.Option(None, "--reference-channels", help=REFERENCE_CHANNELS_HELP)


def cli_read_spec(*, layer: str | None = None, channels: str | None = None, reference_layer: str | None = None,
                  reference_channels: str | None = None, color: str = "luminance", crop: str | None = None,
                  input_transfer: str | None = None) -> Any:
    """The :class:`~ese_toolkit.spec.ReadSpec` of the read options as typed (``--channels R,G,B``, ``--crop X,Y,W,H``).

    Examples
    --------
    >>> cli_read_spec(channels="R,G,B", crop="0,0,8,8").crop
    (0, 0, 8, 8)
    """
    from ..spec import ReadSpec

    return ReadSpec(layer=layer, channels=parse_channels(channels), reference_layer=reference_layer,
                    reference_channels=parse_channels(reference_channels), color=color, crop=parse_crop(crop), input_transfer=input_transfer)


def start_early(workers: int | None, dask: str | None, *modules: str) -> None:
    """Fork the local workers first (not with ``dask``), then import ``modules`` while they run (:mod:`ese_toolkit.parallel`)."""
    from ..parallel import import_in_background, start

    if dask is None:
        start(workers)
    import_in_background(*modules)


def verdict_line(verdict: str, first: str, *, head: str | None = None) -> str:
    """``HEAD: message``: the first message without its own ``verdict: `` prefix; ``head`` defaults to ``verdict.upper()``.

    Examples
    --------
    >>> verdict_line("biased", "biased: 3 tiles")
    'BIASED: 3 tiles'
    """
    rest = first[len(verdict) + 2:] if first.startswith(verdict + ": ") else first
    return f"{verdict.upper() if head is None else head}: {rest}"


def refuse_out_inside(out: Path, *inputs: str | Path) -> None:
    """Refuse an ``--out`` inside any of the ``inputs`` that is a folder, named as given (inputs are never written to)."""
    from ..analysis.read import refuse_input_folder

    for side in inputs:
        if Path(side).is_dir():
            refuse_input_folder(out, {"input_dir": str(side)})
