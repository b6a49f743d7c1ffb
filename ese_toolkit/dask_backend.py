"""Running the chunk tasks on Dask distributed, on one machine or a cluster.

``dask`` is ``"local"`` (a ``LocalCluster`` of processes, one thread each,
started here and closed afterwards), a scheduler address such as
``"tcp://10.0.0.5:8786"`` (an existing cluster; the client is closed
afterwards, the cluster is left running), or a ``distributed.Client``, used
as it is. The shared state (the reference image, the options) is scattered
once to every worker; each task reduces a group of chunks and ships back
only their mergeable accumulators; at most ``window`` tasks per worker are
in flight, and results are yielded in task order, so the reduction is the
same as in local processes.

Workers import ese-toolkit and read the render files themselves: on a
cluster, install the same ese-toolkit version on every worker and keep the
renders on a path every worker sees (see ``docs/scale.md``).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from .errors import InputError, MissingDependencyError
from .parallel import default_workers

__all__ = ["map_chunks_dask", "connect"]

_INSTALL = "pip install 'ese-toolkit[dask]'"


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError(f"dask needs the optional dask extra (dask.distributed is not installed): {_INSTALL}") from None
    return distributed


def connect(dask: Any, *, workers: int | None = None) -> tuple[Any, Callable[[], None]]:
    """A ``(client, close)`` pair for ``dask`` (``"local"``, an address, or a Client)."""
    distributed = _distributed()
    if isinstance(dask, distributed.Client):
        return dask, lambda: None
    if not isinstance(dask, str) or not dask:
        raise InputError(f"dask must be 'local', a scheduler address like tcp://host:8786, or a distributed.Client; got {dask!r}")
    if dask == "local":
        n = workers or default_workers()
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40)
        client = distributed.Client(cluster)

        def close() -> None:
            client.close()
            cluster.close()

        return client, close
    try:
        client = distributed.Client(dask, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {dask}: {exc}") from None
    return client, client.close


def _share(client: Any, state: dict[str, Any]) -> Any:
    """The state as a task argument: inline when small, else scattered once to every worker.

    Small states (the options, a reference of up to a few megabytes) travel
    with each task: a task reads many renders, so this costs little, and it
    needs no transfer between workers (which stalled now and then on a
    LocalCluster in our tests, with ``broadcast=True`` and without).
    """
    import pickle

    if len(pickle.dumps(state, protocol=5)) <= _INLINE_BYTES:
        return state
    return client.scatter(state, broadcast=True, hash=False)


#: States up to this size travel with each task instead of being scattered.
_INLINE_BYTES = 8 << 20


def _task(func: Callable[..., Any], chunk: Any, state: dict[str, Any]) -> Any:
    return func(chunk, **state)


def map_chunks_dask(
    func: Callable[..., Any],
    chunks: Iterable[Any],
    *,
    state: dict[str, Any],
    dask: Any,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    sizes: Sequence[int] | None = None,
    window: int = 2,
) -> Iterator[Any]:
    """Yield ``func(chunk, **state)`` for each chunk, in order, computed on Dask.

    At most ``window`` tasks per worker are in flight (the local pool's
    :class:`~ese_toolkit.prefetch.TaskWindow`).
    """
    from .prefetch import TaskWindow

    chunks = list(chunks)
    if not chunks:
        return
    client, close = connect(dask, workers=workers)
    win = None
    try:
        client.wait_for_workers(1, timeout=120)
        n_workers = max(1, len(client.scheduler_info().get("workers", {})) or (workers or 1))
        shared = _share(client, state)
        run = uuid.uuid4().hex  # task keys unique to this call, even on a long-lived Client

        def submit(task: tuple[int, Any]) -> Any:
            i, c = task
            return client.submit(_task, func, c, shared, pure=False, key=f"ese-chunk-{run}-{i}")

        win = TaskWindow(enumerate(chunks), submit, limit=window * n_workers)
        yield from win.results(_result, progress=progress, sizes=sizes)
    finally:
        for f in win.handles() if win is not None else ():
            f.cancel()
        close()


def _result(task: Any, fut: Any) -> Any:
    """A finished task's result, its memory released on the cluster."""
    out = fut.result()
    fut.release()
    return out
