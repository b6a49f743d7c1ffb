"""Work done ahead, handed over in order: in one background thread, or as a bounded window of submitted tasks.

- :func:`prefetch`: the one-process read loops (``ese check``'s moments, the
  gates) decode a render, then reduce it. Decoding mostly runs without the
  interpreter lock (file reads, libdeflate, the C kernels), so a thread that
  decodes the next renders while the caller reduces the current one uses the
  second core for free, and the order (so every number) is the caller's own.
- :class:`TaskWindow`: the bounded in-order task window of both executors
  (the local pool, :func:`ese_toolkit.parallel.map_chunks`, and Dask,
  :func:`ese_toolkit.dask_backend.map_chunks_dask`): at most ``limit`` tasks in
  flight, results handed on in submission order, a new task submitted only
  when one is handed on, so memory stays bounded whatever the number of renders.
"""

from __future__ import annotations

import queue
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

__all__ = ["prefetch", "Failed", "TaskWindow", "RETRY"]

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


#: What a :meth:`TaskWindow.results` ``wait`` returns after it resubmitted the tasks in flight (:meth:`TaskWindow.resubmit`).
RETRY = object()


class TaskWindow:
    """A bounded in-order window of submitted tasks.

    ``submit(task)`` starts one task and returns its handle (a future);
    :meth:`results` hands the results on in the order of ``tasks``, keeping at
    most ``limit`` in flight: the next task is submitted only when one is
    handed on, so what waits in memory is bounded, and the caller's merging
    overlaps the tasks still running. An executor that can lose its workers
    resubmits what was in flight (:meth:`resubmit`) from its ``wait``.

    Examples
    --------
    >>> from concurrent.futures import ThreadPoolExecutor
    >>> with ThreadPoolExecutor(2) as ex:
    ...     win = TaskWindow(range(5), lambda t: ex.submit(pow, t, 2), limit=2)
    ...     list(win.results(lambda task, fut: fut.result()))
    [0, 1, 4, 9, 16]
    """

    def __init__(self, tasks: Iterable[Any], submit: Callable[[Any], Any], *, limit: int) -> None:
        if int(limit) < 1:
            raise ValueError(f"a task window holds at least 1 task; got limit={limit!r}")
        self.submit = submit
        self.limit = int(limit)
        #: ``(task, handle)`` in submission order.
        self.pending: deque[tuple[Any, Any]] = deque()
        self._source = iter(tasks)

    def fill(self) -> None:
        """Submit tasks until ``limit`` are in flight or none is left."""
        while len(self.pending) < self.limit:
            try:
                task = next(self._source)
            except StopIteration:
                return
            self.pending.append((task, self.submit(task)))

    def resubmit(self, tasks: Iterable[Any]) -> None:
        """Replace the tasks in flight by ``tasks`` (in order), submitted again."""
        self.pending.clear()
        self.pending.extend((t, self.submit(t)) for t in tasks)

    def results(self, wait: Callable[[Any, Any], Any], *, progress: Callable[[int], None] | None = None,
                sizes: Sequence[int] | None = None) -> Iterator[Any]:
        """Yield ``wait(task, handle)`` of the oldest task, in order, topping the window up after each.

        ``wait`` returning :data:`RETRY` (it resubmitted the window) waits
        again on the new oldest task. ``progress`` is called with
        ``sizes[i]`` (or 1) as result ``i`` is handed on.
        """
        self.fill()
        i = 0
        while self.pending:
            out = wait(*self.pending[0])
            if out is RETRY:
                continue
            self.pending.popleft()
            self.fill()
            if progress:
                progress(sizes[i] if sizes else 1)
            i += 1
            yield out

    def handles(self) -> list[Any]:
        """The handles in flight (``None`` where a submit failed)."""
        return [h for _, h in self.pending if h is not None]
