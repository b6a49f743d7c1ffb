"""The ``ese`` command line: a thin typer app over the library.

Each command lives in its own module and forwards to a library function that
returns data; only this layer turns exceptions into messages and exit codes.
"""

from __future__ import annotations

__all__ = ["main", "app"]


def __getattr__(name: str):
    if name == "app":
        from .app import app

        return app
    raise AttributeError(name)


def main() -> None:
    """Console-script entry point.

    At exit, after every other exit handler (the worker pool's shutdown
    included), the objects left are frozen out of the garbage collector:
    the interpreter's last collections would otherwise walk all of them
    (numpy, matplotlib, the results: about 0.15 s of every command).
    """
    import atexit
    import gc

    atexit.register(gc.freeze)  # registered first, so run last
    from .app import app

    app()
