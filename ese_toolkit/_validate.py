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
