"""Running the per-chunk work: in this process, in local processes, or on Dask.

The renders are cut into chunks of consecutive items whose boundaries depend
only on the items (on their file names, see :func:`chunk_bounds`), never on
the number of workers. Each chunk is reduced sequentially, and the chunk
results are merged in chunk order, so the result is the same whatever the
worker count or completion order.

Local processes come from a reusable pool that survives between passes and
calls, like joblib's reusable executor. On Linux the workers are forked
from the calling process (:data:`START_METHOD`): they start in milliseconds
with everything it has imported. Elsewhere a ``forkserver`` (or ``spawn``)
imports :data:`PRELOAD` once. Imports the caller wants done while the workers
run (pandas for the tables, matplotlib for the figures) go through
:func:`import_in_background`, which never overlaps a fork. At
most ``WINDOW`` tasks per worker are in flight: results are yielded in order,
and a new task is submitted only when one is handed on, so memory stays
bounded whatever the number of renders; decoding in the workers overlaps the
merging in the main process.

A worker that dies (an out-of-memory kill, a decoder that segfaults or
aborts) costs only the tasks it had: the pool is restarted and they run
again. Each worker notes the item it is working on (:func:`mark`), so the
caller's ``on_crash`` learns which item was being read when a worker died and
with which signal, and can leave it out of the retry (the analysis skips a
file that killed a worker twice with ``decoder crashed (signal N)``).

Dask is a separate backend (:mod:`ese_toolkit.dask_backend`) with the same
calling convention; the analysis picks one.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from .chunks import CHUNK, MAX_CHUNK, MIN_CHUNK, chunk_bounds, chunked
from .errors import EseError

__all__ = [
    "CHUNK",
    "MIN_CHUNK",
    "MAX_CHUNK",
    "WINDOW",
    "PRELOAD",
    "START_METHOD",
    "import_in_background",
    "release_background_imports",
    "start",
    "WORKER_SETUP",
    "WorkerCrash",
    "chunked",
    "chunk_bounds",
    "map_chunks",
    "submit",
    "mark",
    "in_worker",
    "default_workers",
    "shutdown",
]

#: Tasks in flight per worker.
WINDOW = 2

def _start_method() -> str:
    import multiprocessing as mp

    methods = mp.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


#: How workers start: ``"fork"`` on Linux (cheap: the workers share what the
#: caller imported), else ``"forkserver"`` or ``"spawn"``.
START_METHOD = _start_method()
#: Modules every worker has imported before its first task: a forkserver
#: imports them once (workers fork from it with them loaded); forked workers
#: import what the caller has not, as they start, while the caller prepares.
PRELOAD: list[str] = ["numpy", "OpenEXR", "ese_toolkit.analysis", "ese_toolkit.spectra", "ese_toolkit.io"]
#: ``"module:function"`` entries each new worker imports and calls at start
#: (after the parent's ``sys.path`` is restored in it), e.g. to register a
#: reader; changes take effect at the next pool start (after :func:`shutdown`).
WORKER_SETUP: list[str] = []
#: Pool restarts in a row without a crash that names an item, before giving up.
_BLIND_RESTARTS = 3
_POOL: dict[str, Any] = {}
_BEACON: dict[str, int] = {}
#: Held while modules are imported in the background, and while workers fork:
#: a fork in the middle of an import would leave the child a held import lock.
_FORK_LOCK = threading.Lock()
#: Set once map_chunks has handed out its first tasks (see import_in_background).
_TASKS_RUNNING = threading.Event()


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------- workers


class WorkerCrash(EseError):
    """Workers kept dying without naming an item (the message says how often)."""


def _keep_freed_memory() -> None:
    """Let glibc keep freed blocks for reuse instead of returning them to the system.

    A worker allocates the same few megabytes for every render (the decoded
    planes, the error image, its spectrum); with glibc's defaults each large
    block is a fresh ``mmap`` whose pages fault in again (about a third of a
    worker's system time). No-op where ``mallopt`` does not exist.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return
    m_trim_threshold, m_mmap_threshold = -1, -3
    mallopt(m_mmap_threshold, 32 << 20)  # glibc's largest
    mallopt(m_trim_threshold, 1 << 30)


def _worker_init(beacon_dir: str | None = None, setup: Sequence[str] = ()) -> None:
    import importlib

    # Ctrl-C goes to the whole process group: let the main process handle it
    # (cancel what is queued, keep what is done) instead of every worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _keep_freed_memory()
    for mod in PRELOAD:
        importlib.import_module(mod)
    for entry in setup:
        mod, _, fn = entry.partition(":")
        getattr(importlib.import_module(mod), fn)()
    if beacon_dir is not None:
        _BEACON["fd"] = os.open(os.path.join(beacon_dir, str(os.getpid())), os.O_CREAT | os.O_WRONLY, 0o600)


def mark(token: int | None) -> None:
    """Note, in a pool worker, the item it is working on (``None``: none); a no-op elsewhere.

    If the worker dies, ``map_chunks`` hands the last token to ``on_crash``.
    """
    fd = _BEACON.get("fd")
    if fd is not None:
        os.pwrite(fd, ("" if token is None else str(int(token))).encode().ljust(24), 0)


def in_worker() -> bool:
    """Whether this process is a worker of the local pool."""
    return "fd" in _BEACON


def _read_beacon(beacon_dir: str, pid: int) -> int | None:
    try:
        with open(os.path.join(beacon_dir, str(pid)), "rb") as f:
            text = f.read().strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None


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
    try:
        return func(chunk, **state) if state else func(chunk)
    finally:
        mark(None)


def _pool(n: int) -> Any:
    """The reusable process pool with ``n`` workers (made on first use)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    pool = _POOL.get("pool")
    # A running pool with at least n workers serves (fewer tasks in flight keep the rest idle).
    if pool is not None and _POOL.get("n", 0) >= n and not getattr(pool, "_broken", False) and not getattr(pool, "_shutdown_thread", False):
        return pool
    shutdown()
    ctx = mp.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        ctx.set_forkserver_preload(list(PRELOAD))
    beacons = tempfile.mkdtemp(prefix="ese-workers-")
    pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init, initargs=(beacons, tuple(WORKER_SETUP)))
    _POOL.update(pool=pool, n=n, beacons=beacons, procs={})
    if START_METHOD == "fork":
        # Fork every worker now (the executor forks them all at its first
        # submit), never while a background import runs; they import
        # PRELOAD while the caller goes on.
        with _FORK_LOCK:
            _submit(pool, int, 0, {})
    return pool


def start(workers: int | None = None) -> None:
    """Start the pool of ``workers`` processes now (``None``: all cores; 1: none).

    :func:`map_chunks` starts it when needed; starting it early overlaps the
    start with the caller's own work.
    """
    n = default_workers() if workers is None else int(workers)
    if n > 1:
        _pool(n)


def import_in_background(*modules: str, wait: float = 10.0) -> threading.Thread:
    """Import ``modules`` in a daemon thread once tasks are running (never while workers fork); returns the thread.

    The thread first waits (at most ``wait`` seconds) until :func:`map_chunks`
    has handed out its first tasks: an import holds the interpreter lock most
    of the time, so importing while the main thread lists the files and
    reads the reference would delay the moment the workers start; once they
    run, the main thread only waits for results.

    Examples
    --------
    >>> import_in_background("json", wait=0).join()
    """

    def run() -> None:
        import importlib

        _TASKS_RUNNING.wait(wait)
        with _FORK_LOCK:
            for m in modules:
                try:
                    importlib.import_module(m)
                except ImportError:  # the foreground import will say so
                    pass

    t = threading.Thread(target=run, name="ese-imports", daemon=True)
    t.start()
    return t


def release_background_imports() -> None:
    """Let :func:`import_in_background` threads start now (the work they waited for is under way or over)."""
    _TASKS_RUNNING.set()


def shutdown() -> None:
    """Stop the reusable worker pool (it is restarted when needed)."""
    pool = _POOL.pop("pool", None)
    _POOL.pop("n", None)
    _POOL.pop("procs", None)
    beacons = _POOL.pop("beacons", None)
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)
    if beacons is not None:
        shutil.rmtree(beacons, ignore_errors=True)


atexit.register(shutdown)


def _exit_code(p: Any, timeout: float = 5.0) -> int | None:
    """``p``'s exit code, waiting up to ``timeout`` s; ``None`` while it runs.

    The executor's manager thread joins the workers of a broken pool at the
    same time: the join that loses the race for the child's status returns
    before the winner has recorded it, so one ``join`` can see ``None`` for a
    worker that died (and the crash would go unnamed). Poll until it is known.
    """
    deadline = time.monotonic() + timeout
    while True:
        p.join(timeout=0.05)
        code = p.exitcode
        if code is not None or time.monotonic() >= deadline:
            return code


def _crashes() -> list[tuple[int | None, int]]:
    """``(token, signal)`` of each worker of the broken pool that died by itself."""
    procs = _POOL.get("procs", {})
    out = []
    for pid, p in procs.items():
        code = _exit_code(p)
        # The executor terminates the survivors of a break with SIGTERM.
        if code is None or code == 0 or code == -signal.SIGTERM:
            continue
        out.append((_read_beacon(_POOL["beacons"], pid), -code if code < 0 else code))
    return out


def _submit(pool: Any, func: Callable[..., Any], task: Any, state: dict[str, Any]) -> Any:
    with _main_script_hidden():  # workers start lazily, on submit
        fut = pool.submit(_call, func, task, state)
    _POOL.setdefault("procs", {}).update(getattr(pool, "_processes", None) or {})
    return fut


def _star(job: tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]]) -> Any:
    func, args, kwargs = job
    return func(*args, **kwargs)


def submit(func: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Run ``func(*args, **kwargs)`` in the running local pool, if there is one; returns its future, else ``None``.

    For work the main process can hand off while it does something else (the
    EXR outputs are written there while the figures are drawn). ``None``
    (no pool, or a broken one): the caller runs it itself.
    """
    pool = _POOL.get("pool")
    if pool is None or getattr(pool, "_broken", False) or getattr(pool, "_shutdown_thread", False):
        return None
    try:
        return _submit(pool, _star, (func, args, kwargs), {})
    except RuntimeError:  # shut down meanwhile (BrokenProcessPool is a RuntimeError)
        return None


def map_chunks(
    func: Callable[..., Any],
    chunks: Iterable[Any],
    *,
    state: dict[str, Any],
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    sizes: Sequence[int] | None = None,
    window: int = WINDOW,
    on_crash: Callable[[list[Any], list[tuple[int | None, int]]], Sequence[Any]] | None = None,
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
        Keyword arguments shared by all chunks (the reference, the options);
        local workers get it with each task (it is small next to the renders
        a chunk reads).
    workers
        Local processes; ``None``: all cores; 1: in this process.
    progress
        Called with ``sizes[i]`` (or 1) when chunk ``i`` is handed on.
    window
        Tasks in flight per worker.
    on_crash
        When a worker dies, the pool is restarted and the tasks in flight
        run again as ``on_crash(tasks, crashes)`` returns them (same length
        and order; ``crashes``: ``(token, signal)`` of each worker that died,
        the token being what it last passed to :func:`mark`). ``None``: run
        them as they were. After :data:`_BLIND_RESTARTS` restarts in a row whose crashes
        name no item, :class:`WorkerCrash` is raised.

    Examples
    --------
    >>> list(map_chunks(pow, [7, 9], state={"exp": 2}, workers=1))
    [49, 81]
    """
    n_workers = default_workers() if workers is None else int(workers)
    if not isinstance(chunks, Sequence):
        chunks = list(chunks) if n_workers <= 1 else chunks
    if n_workers <= 1 or (isinstance(chunks, Sequence) and len(chunks) <= 1):
        _TASKS_RUNNING.set()
        for i, c in enumerate(chunks):
            out = func(c, **state)
            if progress:
                progress(sizes[i] if sizes else 1)
            yield out
        return
    if isinstance(chunks, Sequence):
        n_workers = min(n_workers, len(chunks))
    yield from _map_pool(func, chunks, state=state, n_workers=n_workers, progress=progress, sizes=sizes, window=window, on_crash=on_crash)


def _map_pool(func, chunks, *, state, n_workers, progress, sizes, window, on_crash) -> Iterator[Any]:
    """:func:`map_chunks` on the local pool: a :class:`~ese_toolkit.prefetch.TaskWindow` of ``window`` tasks per worker, restarted on a crash."""
    from concurrent.futures.process import BrokenProcessPool

    from .prefetch import RETRY, TaskWindow

    pool, blind = _pool(n_workers), 0  # the pool in use; restarts in a row with no crash named

    def submit(task: Any) -> Any:
        try:
            return _submit(pool, func, task, state)
        except BrokenProcessPool:  # broke since the last result: handled with the next one
            return None

    def wait(task: Any, fut: Any) -> Any:
        nonlocal pool, blind
        try:
            if fut is None:
                raise BrokenProcessPool("the pool broke while this task was submitted")
            return fut.result()
        except BrokenProcessPool:
            crashes = _crashes()
            blind = 0 if any(t is not None for t, _ in crashes) else blind + 1
            if blind > _BLIND_RESTARTS:
                raise WorkerCrash(f"worker processes died {blind} times in a row (signals {sorted({s for _, s in crashes})}); giving up") from None
            tasks = [t for t, _ in win.pending]
            if on_crash is not None:
                tasks = list(on_crash(tasks, crashes))
            n_pool = _POOL.get("n", n_workers)
            shutdown()
            pool = _pool(n_pool)
            win.resubmit(tasks)
            return RETRY

    win = TaskWindow(chunks, submit, limit=window * n_workers)
    ok = False
    try:
        win.fill()
        _TASKS_RUNNING.set()
        yield from win.results(wait, progress=progress, sizes=sizes)
        ok = True
    finally:
        if not ok:
            running = win.handles()
            for f in running:
                f.cancel()
            if any(not f.done() for f in running):
                # Interrupted: do not keep workers busy with abandoned work.
                shutdown()
