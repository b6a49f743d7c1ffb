"""Shared argument checks used at every public entry point.

Each check raises :class:`ValueError` or :class:`TypeError` (through
:class:`ese_toolkit.errors.InputError`) naming what was expected and what was
received.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "check_choice",
    "check_borders",
    "check_probability",
    "check_positive_int",
    "check_image",
    "check_optional_str",
    "check_names",
]


def check_choice(name: str, value: Any, choices: Iterable[str] | Mapping[str, Any]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise naming them all."""
    options = list(choices)
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value


def check_borders(borders: Iterable[float]) -> tuple[float, ...]:
    """Percentile borders: strictly increasing numbers inside (0, 100)."""
    try:
        values = tuple(float(b) for b in borders)
    except (TypeError, ValueError):
        raise InputError(f"borders must be numbers in (0, 100); got {borders!r}") from None
    if not values:
        raise InputError("borders must hold at least one percentile; got none")
    if any(not 0 < b < 100 for b in values) or any(b >= a for b, a in zip(values, values[1:])):
        raise InputError(f"borders must be strictly increasing percentiles in (0, 100); got {values}")
    return values


def check_probability(name: str, value: float) -> float:
    """A number strictly between 0 and 1 (a confidence level or an alpha)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number in (0, 1); got {value!r}") from None
    if not 0.0 < v < 1.0:
        raise InputError(f"{name} must be in (0, 1); got {v}")
    return v


def check_positive_int(name: str, value: Any, *, minimum: int = 1) -> int:
    """An integer no smaller than ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be an integer >= {minimum}; got {value!r}")
    if value < minimum:
        raise InputError(f"{name} must be >= {minimum}; got {value}")
    return int(value)


def check_image(name: str, array: Any) -> np.ndarray:
    """An ``H x W`` or ``H x W x C`` numeric array, returned as float64 ``H x W x C``."""
    a = np.asarray(array)
    if a.dtype.kind not in "fiu":
        raise InputError(f"{name} must be a numeric array; got dtype {a.dtype}")
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise InputError(f"{name} must be H x W or H x W x C; got shape {np.shape(array)}")
    return a.astype(np.float64, copy=False)


def check_optional_str(name: str, value: Any) -> str | None:
    """``None`` or a string (a layer name; ``""`` is the unprefixed layer)."""
    if value is not None and not isinstance(value, str):
        raise InputError(f"{name} must be a string or None; got {value!r}")
    return value


def check_names(name: str, value: Any) -> tuple[str, ...] | None:
    """``None`` or a non-empty sequence of non-empty strings (channel names), as a tuple.

    Examples
    --------
    >>> check_names("channels", ["R", "G", "B"])
    ('R', 'G', 'B')
    """
    if value is None:
        return None
    if isinstance(value, str) or not isinstance(value, Iterable):
        raise InputError(f"{name} must be a sequence of channel names like ('R', 'G', 'B') or None; got {value!r}")
    out = tuple(value)
    if not out or not all(isinstance(v, str) and v for v in out):
        raise InputError(f"{name} must be a sequence of channel names like ('R', 'G', 'B') or None; got {value!r}")
    return out
