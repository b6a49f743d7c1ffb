"""Running the per-chunk work: in this process, in local processes, or on Dask.

The renders are cut into chunks of consecutive items whose boundaries depend
only on the items (on their file names, see :func:`chunk_bounds`), never on
the number of workers. Each chunk is reduced sequentially, and the chunk
results are merged in chunk order, so the result is the same whatever the
worker count or completion order.

Local processes come from a reusable pool (``forkserver``: the heavy imports
are preloaded once, workers are forked from it, and the pool survives between
passes and calls, like joblib's reusable executor). At most ``WINDOW`` tasks
per worker are in flight: results are yielded in order, and a new task is
submitted only when one is handed on, so memory stays bounded whatever the
number of renders; decoding in the workers overlaps the merging in the main
process.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import signal
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

__all__ = ["CHUNK", "MIN_CHUNK", "MAX_CHUNK", "WINDOW", "chunked", "chunk_bounds", "map_chunks", "default_workers", "shutdown"]

#: Mean renders per chunk (a unit of work, of merging and of caching).
CHUNK = 12
#: Smallest and largest chunk (name-defined boundaries are suppressed below
#: ``MIN_CHUNK`` and forced at ``MAX_CHUNK``).
MIN_CHUNK = 6
MAX_CHUNK = 24
#: Tasks in flight per worker.
WINDOW = 2

_PRELOAD = ["numpy", "scipy.fft", "OpenEXR", "ese_toolkit.analysis", "ese_toolkit.spectra", "ese_toolkit.io"]
_POOL: dict[str, Any] = {}


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def chunked(n: int, size: int = CHUNK) -> list[range]:
    """``range`` objects of ``size`` consecutive indices covering ``0..n-1`` in order.

    Examples
    --------
    >>> chunked(5, 2)
    [range(0, 2), range(2, 4), range(4, 5)]
    """
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


def _cut(name: str) -> bool:
    h = hashlib.blake2b(name.encode("utf-8", "surrogateescape"), digest_size=8).digest()
    return int.from_bytes(h, "little") % (CHUNK - MIN_CHUNK + 1) == 0


def chunk_bounds(names: Sequence[str]) -> list[range]:
    """Content-defined chunks of a list of names: ``range`` objects in order.

    A chunk ends before a name whose hash says so (once the chunk holds
    ``MIN_CHUNK`` items), or when it reaches ``MAX_CHUNK``. Boundaries depend
    only on the names around them, so appending files leaves all earlier
    chunks as they were but the last, and inserting or removing one file
    changes only the chunk it falls in (rarely its neighbour): cached chunk
    results stay valid (see :mod:`ese_toolkit.cache`).

    Examples
    --------
    >>> names = [f"r_{i:03d}.exr" for i in range(100)]
    >>> b = chunk_bounds(names)
    >>> sum(len(r) for r in b), b == chunk_bounds(names)
    (100, True)
    >>> chunk_bounds(names + ["r_100.exr"])[: len(b) - 1] == b[:-1]
    True
    """
    out: list[range] = []
    start = 0
    for i, nm in enumerate(names):
        size = i - start
        if size >= MAX_CHUNK or (size >= MIN_CHUNK and _cut(nm)):
            out.append(range(start, i))
            start = i
    if start < len(names):
        out.append(range(start, len(names)))
    return out


# --------------------------------------------------------------------- workers


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group: let the main process handle it
    # (cancel what is queued, keep what is done) instead of every worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _main_script_hidden() -> Iterator[None]:
    """Keep new workers from re-running the user's script.

    Non-fork workers re-import a ``__main__`` that was run as a file, so a
    plain script calling :func:`ese_toolkit.analyze` without an
    ``if __name__ == "__main__":`` guard would run again in every worker (and
    fail). The tasks only need :mod:`ese_toolkit`, so the script's path is
    hidden while workers start.
    """
    main = sys.modules.get("__main__")
    hide = main is not None and getattr(getattr(main, "__spec__", None), "name", None) is None and hasattr(main, "__file__")
    saved = main.__file__ if hide else None
    if hide:
        del main.__file__
    try:
        yield
    finally:
        if hide:
            main.__file__ = saved


def _call(func: Callable[..., Any], chunk: Any, state: dict[str, Any]) -> Any:
    return func(chunk, **state)


def _pool(n: int) -> Any:
    """The reusable process pool with ``n`` workers (made on first use)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    pool = _POOL.get("pool")
    if pool is not None and _POOL.get("n") == n and not getattr(pool, "_broken", False) and not getattr(pool, "_shutdown_thread", False):
        return pool
    shutdown()
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
    if "forkserver" in methods:
        ctx.set_forkserver_preload(_PRELOAD)
    pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init)
    _POOL.update(pool=pool, n=n)
    return pool


def shutdown() -> None:
    """Stop the reusable worker pool (it is restarted when needed)."""
    pool = _POOL.pop("pool", None)
    _POOL.pop("n", None)
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown)


def map_chunks(
    func: Callable[..., Any],
    chunks: Iterable[Any],
    *,
    state: dict[str, Any],
    workers: int | None = None,
    dask: Any = None,
    progress: Callable[[int], None] | None = None,
    sizes: Sequence[int] | None = None,
    window: int = WINDOW,
) -> Iterator[Any]:
    """Yield ``func(chunk, **state)`` for each chunk, in chunk order.

    Parameters
    ----------
    func
        A module-level function (it is pickled by reference).
    chunks
        The work items; consumed lazily, at most ``window`` per worker ahead
        of what has been yielded.
    state
        Keyword arguments shared by all chunks (the reference, the options).
        Local workers get it with each task (it is small next to the renders
        a chunk reads); Dask scatters it once to every worker.
    workers
        Local processes; ``None``: all cores; 1: in this process.
    dask
        ``None``, ``"local"``, a scheduler address or a ``distributed.Client``
        (see :mod:`ese_toolkit.dask_backend`).
    progress
        Called with ``sizes[i]`` (or 1) when chunk ``i`` is handed on.
    window
        Tasks in flight per worker.

    Examples
    --------
    >>> list(map_chunks(pow, [7, 9], state={"exp": 2}, workers=1))
    [49, 81]
    """
    n_workers = default_workers() if workers is None else int(workers)
    if dask is not None:
        from .dask_backend import map_chunks_dask

        yield from map_chunks_dask(func, chunks, state=state, dask=dask, workers=workers, progress=progress, sizes=sizes, window=window)
        return
    if not isinstance(chunks, Sequence):
        chunks = list(chunks) if n_workers <= 1 else chunks
    if n_workers <= 1 or (isinstance(chunks, Sequence) and len(chunks) <= 1):
        for i, c in enumerate(chunks):
            out = func(c, **state)
            if progress:
                progress(sizes[i] if sizes else 1)
            yield out
        return
    if isinstance(chunks, Sequence):
        n_workers = min(n_workers, len(chunks))
    pool = _pool(n_workers)
    source = iter(chunks)
    pending: deque = deque()

    def top_up() -> None:
        while len(pending) < window * n_workers:
            try:
                c = next(source)
            except StopIteration:
                return
            with _main_script_hidden():  # workers start lazily, on submit
                pending.append(pool.submit(_call, func, c, state))

    i = 0
    ok = False
    try:
        top_up()
        while pending:
            out = pending.popleft().result()
            top_up()
            if progress:
                progress(sizes[i] if sizes else 1)
            i += 1
            yield out
        ok = True
    finally:
        if not ok:
            for f in pending:
                f.cancel()
            if any(not f.done() for f in pending):
                # Interrupted: do not keep workers busy with abandoned work.
                shutdown()
