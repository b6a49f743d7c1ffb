"""The units of work of a pass: consecutive renders grouped into chunks, by name.

A chunk is what one task reduces, what is merged in order and what the cache
keeps prefixes of (:mod:`ese_toolkit.cache`). Its boundaries depend only on
the renders' names (:func:`chunk_bounds`), never on the worker count, so the
merge order, and so every number, is the same on any number of workers and
on Dask.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

__all__ = ["CHUNK", "MIN_CHUNK", "MAX_CHUNK", "chunked", "chunk_bounds"]

#: Mean renders per chunk (a unit of work, of merging and of caching). Small
#: enough that the last chunk does not leave a core idle for long, large
#: enough that merging (about 10 ms per chunk of 512 x 512 RGB) stays cheap.
CHUNK = 8
#: Smallest and largest chunk (name-defined boundaries are suppressed below
#: ``MIN_CHUNK`` and forced at ``MAX_CHUNK``).
MIN_CHUNK = 4
MAX_CHUNK = 12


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
