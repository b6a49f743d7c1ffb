"""What every command shares: turning user errors into one line and exit code 2."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer

__all__ = ["guarded", "fail", "echo_err", "parse_channels", "input_transfer_option", "INPUT_TRANSFER_HELP", "ci_outputs",
           "workers_option", "dask_option", "WORKERS_HELP", "DASK_HELP"]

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
            fail(str(exc))
        except (ValueError, TypeError) as exc:
            # Argument errors raised by the library's shared checks.
            fail(str(exc))
        except OSError as exc:
            fail(f"{exc.strerror or exc}: {exc.filename}" if getattr(exc, "filename", None) else str(exc))

    return wrapper  # type: ignore[return-value]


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


def ci_outputs(result: Any, *, junit: Any = None, inconclusive: str = "fail") -> None:
    """Write ``--junit FILE`` and append the job summary when ``$GITHUB_STEP_SUMMARY`` is set (:mod:`ese_toolkit.ci`)."""
    from ..ci import append_step_summary, write_junit

    if junit is not None:
        write_junit(result, junit, inconclusive=inconclusive)
    append_step_summary(result, inconclusive=inconclusive)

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
