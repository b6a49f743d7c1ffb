"""One pass of the render stream for any command: chunks, cache, workers or Dask, crash recovery.

:func:`run_stream` is what :func:`ese_toolkit.gates.check` and
self-convergence call (``ese analyze`` drives :func:`~.runner.run_pass`
itself, for its two passes): the items are cut into name-defined chunks
(:func:`chunks_of`), the cache is opened (refused inside the input folder),
and the stage's chunk results (:mod:`.stages`) are merged in chunk order.
``docs/architecture.md`` draws the whole stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from typing import Any

from ..spec import PassSpec
from .read import Item
from .reduce import Chunk

__all__ = ["chunks_of", "check_workers", "run_stream"]


def chunks_of(items: Sequence[Item]) -> list[Chunk]:
    """Chunks fixed by the file names (or by position, for arrays): :func:`ese_toolkit.chunks.chunk_bounds`."""
    from ..chunks import CHUNK, chunk_bounds, chunked

    if not items:
        return []
    bounds = chunk_bounds([it.name for it in items]) if items[0].path is not None else chunked(len(items), CHUNK)
    return [Chunk(tuple(items[i] for i in r)) for r in bounds]


def check_workers(workers: Any) -> int | None:
    """``workers`` validated: a positive integer or ``None`` (all cores)."""
    import numpy as np

    from ..errors import InputError

    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1):
        raise InputError(f"workers must be a positive integer or None; got {workers!r}")
    return None if workers is None else int(workers)


def run_stream(
    stage: str,
    items: Sequence[Item],
    state: PassSpec | dict[str, Any],
    *,
    info: dict[str, Any],
    workers: int | None = None,
    dask: Any = None,
    cache_dir: str | PathLike | None = None,
    fresh: bool = False,
    progress: Any = False,
    description: str = "reading renders",
) -> tuple[Any, dict[str, int]]:
    """Reduce ``items`` by stage ``stage`` (:func:`.stages.pass_kind`) with ``state``; ``(merged result, cache stats)``.

    ``state``: the stage's :class:`~ese_toolkit.spec.PassSpec` (or a mapping
    of its fields, :func:`~ese_toolkit.spec.pass_spec`);
    ``workers``: local processes (``None``: all cores; 1: this process);
    ``dask``: ``"local"``, an address or a Client; ``cache_dir``: keep each
    chunk's result there (``fresh``: ignore what it holds). The result does
    not depend on any of them, bit for bit.
    """
    from ..parallel import in_worker, start
    from .runner import CrashLedger, identities, open_cache, run_pass

    workers = check_workers(workers)
    if in_worker():  # a pass handed to a pool worker (compare's early check) runs there, never in a pool of its own
        workers, dask = 1, None
    if dask is None:
        start(workers)
    cache = open_cache(cache_dir, fresh, items, info) if items else None
    out = run_pass(stage, chunks_of(items), state, workers=workers, dask=dask, cache=cache, idents=identities(items, cache),
                   progress=progress, description=description, ledger=CrashLedger())
    if cache is not None:
        cache.prune()
    return out
