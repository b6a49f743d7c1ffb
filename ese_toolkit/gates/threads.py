"""A small thread pool for the bias gate's test stage (numpy and ``scipy.special`` release the GIL in their loops).

The tests after the read pass are elementwise or tile sums over image-sized
arrays; independent pieces of that work (the tile levels) run on
:data:`THREADS` threads. The numbers do not depend on it: every piece
computes exactly what it would compute alone, and the results are taken in
the order of the calls.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

from ..parallel import default_workers

__all__ = ["THREADS", "run_all"]

T = TypeVar("T")

#: Threads the test stage uses (the usable cores, at most 4).
THREADS = max(1, min(4, default_workers()))

_inside = threading.local()


def run_all(calls: Sequence[Callable[[], T]], *, threads: int | None = None) -> list[T]:
    """Run the ``calls`` on up to ``threads`` threads (default :data:`THREADS`); their results in the order given.

    The first call is started first (order them largest first). A call made
    from inside one of these threads runs the nested calls in its own thread
    (no pool waits on itself). The first exception raised by a call is
    raised here, after every call has finished.

    Examples
    --------
    >>> run_all([lambda: 1, lambda: 2, lambda: 3], threads=2)
    [1, 2, 3]
    """
    n = THREADS if threads is None else max(1, int(threads))
    if n == 1 or len(calls) < 2 or getattr(_inside, "active", False):
        return [c() for c in calls]
    from concurrent.futures import ThreadPoolExecutor

    def guarded(c: Callable[[], T]) -> T:
        _inside.active = True
        try:
            return c()
        finally:
            _inside.active = False

    with ThreadPoolExecutor(max_workers=min(n, len(calls)), thread_name_prefix="ese-tests") as ex:
        futures = [ex.submit(guarded, c) for c in calls]
        errors = [f.exception() for f in futures]
    for e in errors:
        if e is not None:
            raise e
    return [f.result() for f in futures]
