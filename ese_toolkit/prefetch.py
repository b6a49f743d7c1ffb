"""Work done ahead in one background thread, handed over in order.

The one-process read loops (``ese check``'s moments, the gates) decode a
render, then reduce it. Decoding mostly runs without the interpreter lock
(file reads, libdeflate, the C kernels), so a thread that decodes the next
renders while the caller reduces the current one uses the second core for
free, and the order (so every number) is the caller's own.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

__all__ = ["prefetch", "Failed"]

T = TypeVar("T")

_DONE = object()


class Failed:
    """What :func:`prefetch` hands over for an item whose work raised: the exception, to re-raise or record."""

    __slots__ = ("error",)

    def __init__(self, error: BaseException) -> None:
        self.error = error

    def __repr__(self) -> str:
        return f"Failed({self.error!r})"


def prefetch(func: Callable[[T], Any], items: Iterable[T], *, depth: int = 2) -> Iterator[tuple[T, Any]]:
    """Yield ``(item, func(item))`` in the order of ``items``, computed up to ``depth`` items ahead in a thread.

    An item whose ``func`` raised yields ``(item, Failed(exc))``; the thread
    goes on with the next. Closing the generator early (``break``, an
    exception in the caller) stops the thread after the item it is on.
    ``depth`` < 1 computes each item in the caller's thread, when asked.

    Examples
    --------
    >>> [(x, y) for x, y in prefetch(lambda v: 10 // v, [1, 2, 5])]
    [(1, 10), (2, 5), (5, 2)]
    >>> [type(y).__name__ for _, y in prefetch(lambda v: 10 // v, [1, 0, 2])]
    ['int', 'Failed', 'int']
    """
    if depth < 1:
        for it in items:
            yield it, _call(func, it)
        return
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def run() -> None:
        try:
            for it in items:
                out = (it, _call(func, it))
                while not stop.is_set():
                    try:
                        q.put(out, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
        except BaseException as exc:  # the items' iterator itself failed: hand it over
            q.put((_DONE, exc))
            return
        q.put((_DONE, None))

    t = threading.Thread(target=run, name="ese-prefetch", daemon=True)
    t.start()
    try:
        while True:
            it, out = q.get()
            if it is _DONE:
                if out is not None:
                    raise out
                return
            yield it, out
    finally:
        stop.set()
        while t.is_alive():  # let a blocked put finish
            try:
                q.get(timeout=0.1)
            except queue.Empty:
                pass


def _call(func: Callable[[T], Any], it: T) -> Any:
    try:
        return func(it)
    except Exception as exc:
        return Failed(exc)
