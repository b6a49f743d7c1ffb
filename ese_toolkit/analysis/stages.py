"""The kinds of pass the runner executes, by stage name: a chunk reduction with its merge and its cache form.

:func:`~.runner.run_pass` knows nothing of what a pass accumulates: it asks
:func:`pass_kind` for the stage's :class:`PassKind` (the analysis' ``"mean"``
and ``"error"`` passes of :mod:`.reduce`, the bias gate's ``"gates"`` pass of
:mod:`ese_toolkit.gates.stream`, self-convergence's ``"selfconv"``), so every
command gets the pool, Dask, the cache and crash recovery from one runner.
A kind whose module is not imported yet (a fresh Dask worker) is imported on
first use (:data:`LAZY`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .reduce import STAGES, Chunk, ChunkResult, accumulator_bytes, from_arrays, merge, to_arrays

__all__ = ["PassKind", "LAZY", "register_pass", "pass_kind"]


@dataclass(frozen=True)
class PassKind:
    """One kind of pass: ``reduce(chunk, crashed=..., **state)`` gives a chunk result; results merge in chunk order.

    ``empty()`` is the result of no chunk; ``merge(acc, r)`` folds ``r``
    into ``acc`` in place; ``to_arrays(r, chunk)`` / ``from_arrays(d, chunk)``
    are the cache form (``from_arrays`` returns ``None`` for a damaged
    entry); ``nbytes(r)`` the size of its image-sized accumulators.
    """

    reduce: Callable[..., Any]
    empty: Callable[[], Any]
    merge: Callable[[Any, Any], None]
    to_arrays: Callable[[Any, Chunk], dict[str, np.ndarray]]
    from_arrays: Callable[[Mapping[str, np.ndarray] | None, Chunk], Any]
    nbytes: Callable[[Any], int]

    def fold(self, results: Iterable[Any]) -> Any:
        """The merge of ``results`` in order."""
        acc = self.empty()
        for r in results:
            self.merge(acc, r)
        return acc


_KINDS: dict[str, PassKind] = {
    name: PassKind(fn, ChunkResult, merge, to_arrays, from_arrays, accumulator_bytes) for name, fn in STAGES.items()
}
#: Stage name -> the module that registers it (imported on first use).
LAZY: dict[str, str] = {"gates": "ese_toolkit.gates.stream", "selfconv": "ese_toolkit.rates.stream"}


def register_pass(name: str, kind: PassKind) -> None:
    """Make ``kind`` the pass of stage ``name``."""
    if not isinstance(kind, PassKind):
        raise TypeError(f"kind must be a PassKind; got {type(kind).__name__}")
    _KINDS[name] = kind


def pass_kind(name: str) -> PassKind:
    """The :class:`PassKind` of stage ``name``.

    Examples
    --------
    >>> pass_kind("error").empty().mse
    []
    """
    if name not in _KINDS and name in LAZY:
        importlib.import_module(LAZY[name])
    try:
        return _KINDS[name]
    except KeyError:
        raise ValueError(f"unknown pass stage {name!r}; known: {sorted({*_KINDS, *LAZY})}") from None
