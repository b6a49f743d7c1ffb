"""Running the per-chunk work: in this process, in local processes, or on Dask.

The renders are cut into chunks of :data:`CHUNK` consecutive items, a size
that does not depend on the number of workers. Each chunk is reduced
sequentially and the chunk results are merged in chunk order, so the result
is the same whatever the worker count or completion order.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ["CHUNK", "chunked", "map_chunks", "default_workers"]

#: Renders per task. Fixed, so that the reduction order never depends on workers.
CHUNK = 8

_STATE: dict[str, Any] = {}


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def chunked(n: int, size: int = CHUNK) -> list[range]:
    """``range`` objects covering ``0..n-1`` in order."""
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


def _init(state: dict[str, Any]) -> None:
    _STATE.clear()
    _STATE.update(state)


def _call(func: Callable[..., Any], chunk: Any) -> Any:
    return func(chunk, **_STATE)


def map_chunks(
    func: Callable[..., Any],
    chunks: Sequence[Any],
    *,
    state: dict[str, Any],
    workers: int | None = None,
    dask: Any = None,
    progress: Callable[[int], None] | None = None,
    sizes: Sequence[int] | None = None,
) -> Iterator[Any]:
    """Yield ``func(chunk, **state)`` for each chunk, in chunk order.

    ``state`` (the reference image, the options) is sent to each worker once.
    ``progress(k)`` is called with the number of items each finished chunk held.
    """
    n_workers = default_workers() if workers is None else int(workers)
    if dask is not None:
        from .dask_backend import map_chunks_dask

        yield from map_chunks_dask(func, chunks, state=state, dask=dask, progress=progress, sizes=sizes)
        return
    if n_workers <= 1 or len(chunks) <= 1:
        for i, c in enumerate(chunks):
            out = func(c, **state)
            if progress:
                progress(sizes[i] if sizes else 1)
            yield out
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn")
    with ProcessPoolExecutor(max_workers=min(n_workers, len(chunks)), mp_context=ctx, initializer=_init, initargs=(state,)) as pool:
        futures = [pool.submit(_call, func, c) for c in chunks]
        try:
            for i, f in enumerate(futures):
                out = f.result()
                if progress:
                    progress(sizes[i] if sizes else 1)
                yield out
        except BaseException:
            for f in futures:
                f.cancel()
            raise
