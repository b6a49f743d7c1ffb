"""Exceptions that mean "the user's input is wrong", as opposed to a bug.

The CLI turns every :class:`EseError` into one readable line and exit code 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = ["EseError", "InputError", "ReadError", "MissingDependencyError"]


class EseError(Exception):
    """Base class of all errors the toolkit raises for bad input or setup."""


class InputError(EseError, ValueError):
    """Bad arguments, missing folders, too few usable renders."""


class ReadError(EseError, OSError):
    """A file could not be read as an image (the message says why)."""


class MissingDependencyError(EseError, ImportError):
    """An optional dependency is missing; the message says how to install it."""
