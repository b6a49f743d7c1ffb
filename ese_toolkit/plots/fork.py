"""Drawing figures on two cores: half in a forked child, half here.

Matplotlib draws in Python, on one core. The default figure set is seven
independent figures, so on a machine with two usable cores it is split in
two parts of about equal cost (:func:`kind_cost`: per kind and image size): a
forked child draws and writes one part while this process writes the other
outputs (``alongside``) and draws the rest. Forking
shares the analysis and every imported module at no cost; the child writes
its files and leaves with ``os._exit`` (no interpreter shutdown, no flushing
of this process' buffers). If the child fails in any way (an exception, a
signal), this process draws the child's part itself, so the result never
depends on the fork. Without ``os.fork`` (Windows) or with one usable core,
everything is drawn here.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

__all__ = ["KIND_COST", "KIND_COST_PER_MP", "CHILD_TIMEOUT", "kind_cost", "usable_cpus", "can_fork", "split_by_cost", "run_split"]

T = TypeVar("T")

#: CPU seconds of drawing and writing each default figure whatever the image size (warm, 150 dpi; fitted with
#: :data:`KIND_COST_PER_MP` to 512 x 512 and 1920 x 1080 analyses, ``benchmarks/bench_outputs.py``).
KIND_COST = {"ese": 0.13, "sdpp": 0.09, "errors": 0.13, "spectrum": 0.11, "mse": 0.15, "convergence": 0.10, "bias": 0.16, "thumbnails": 0.10}

#: CPU seconds more per megapixel of the analysis' images (the box averages, quantiles and tone mapping of the image panels).
KIND_COST_PER_MP = {"sdpp": 0.02, "errors": 0.07, "spectrum": 0.05, "bias": 0.03, "thumbnails": 0.11}


#: Seconds the child may take after this process finished its own part (at least; ten times that part if longer)
#: before it is killed and its part drawn here (a fork that hangs must not hang the command).
CHILD_TIMEOUT = 60.0


def kind_cost(kind: str, megapixels: float = 0.0) -> float:
    """Estimated CPU seconds of one default figure of an analysis of ``megapixels`` (:data:`KIND_COST`, :data:`KIND_COST_PER_MP`).

    Examples
    --------
    >>> round(kind_cost("thumbnails", 2.0736), 3), kind_cost("ese", 2.0736), kind_cost("unknown")
    (0.328, 0.13, 0.1)
    """
    return KIND_COST.get(kind, 0.1) + KIND_COST_PER_MP.get(kind, 0.0) * megapixels


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity where the OS tells, else the CPU count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def can_fork() -> bool:
    """Whether :func:`run_split` would fork: ``os.fork`` exists and two cores are usable."""
    return hasattr(os, "fork") and usable_cpus() >= 2


def split_by_cost(items: Sequence[T], cost: Callable[[T], float], *, start: tuple[float, float] = (0.0, 0.0)) -> tuple[list[T], list[T]]:
    """Two parts of about equal total cost (largest first, each to the lighter part), in the items' order.

    ``start`` is the load each part has before any item (the work the second
    part's process does besides its items).

    Examples
    --------
    >>> split_by_cost(["a", "b", "c", "d"], {"a": 3, "b": 1, "c": 1, "d": 1}.get)
    (['a'], ['b', 'c', 'd'])
    >>> split_by_cost(["a", "b", "c", "d"], {"a": 3, "b": 1, "c": 1, "d": 1}.get, start=(0.0, 2.5))
    (['a', 'c'], ['b', 'd'])
    """
    loads = [float(start[0]), float(start[1])]
    part = {}
    for i in sorted(range(len(items)), key=lambda j: -cost(items[j])):
        side = 0 if loads[0] <= loads[1] else 1
        part[i] = side
        loads[side] += cost(items[i])
    return [x for i, x in enumerate(items) if part[i] == 0], [x for i, x in enumerate(items) if part[i] == 1]


def _quiet_imports() -> None:
    """Wait for the toolkit's background imports (a fork while a thread holds an import lock can hang the child)."""
    for t in threading.enumerate():
        if t.name == "ese-imports" and t is not threading.current_thread():
            t.join()


def run_split(items: Sequence[T], run: Callable[[Sequence[T]], object], *, cost: Callable[[T], float],
              alongside: Callable[[], object] | None = None, alongside_cost: float = 0.0) -> bool:
    """``run(part)`` for two parts of ``items`` at once, one in a forked child; returns whether it forked.

    ``run`` must leave its results outside the process (files). Everything
    ``run`` imports should be imported before the call: the child imports
    nothing new in the common case. When the child does not exit with 0
    (an exception, a signal, or still running :data:`CHILD_TIMEOUT` seconds
    after this process' part), its part is run here.

    ``alongside`` is work of this process that needs none of ``run``'s
    results (``Analysis.save`` writes its tables and EXR files there): it is
    called once, after the fork and before this process' part, and the items
    are split so that it and this process' part cost about what the child's
    part costs (``alongside_cost``, in the unit of ``cost``). A thread it
    starts is not in the child (it starts after the fork). Without a fork it
    is called before ``run(items)``.
    """
    forks = can_fork() and (len(items) >= 2 or (len(items) == 1 and alongside is not None))
    if not forks:
        if alongside is not None:
            alongside()
        run(items)
        return False
    theirs, mine = split_by_cost(items, cost, start=(0.0, alongside_cost if alongside is not None else 0.0))
    _quiet_imports()
    pid = os.fork()
    if pid == 0:  # the child: its part, then leave without running the parent's exit handlers
        code = 1
        try:
            with contextlib.suppress(ValueError):  # ^C stops the child at once (only settable from the main thread)
                signal.signal(signal.SIGINT, signal.SIG_DFL)
            run(theirs)
            code = 0
        finally:
            os._exit(code)
    done = False
    try:
        t0 = time.monotonic()
        if alongside is not None:
            alongside()
        run(mine)
        status = _wait(pid, max(CHILD_TIMEOUT, 10 * (time.monotonic() - t0)))
        done = True
    finally:
        if not done:  # an exception here (or ^C): stop the child, never leave it behind
            _kill(pid)
    if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0):
        run(theirs)
    return True


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


def _wait(pid: int, timeout: float) -> int:
    """The child's wait status; a child still running after ``timeout`` seconds is killed (status of SIGKILL)."""
    deadline = time.monotonic() + timeout
    pause = 0.001
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        if time.monotonic() > deadline:
            _kill(pid)
            return signal.SIGKILL  # as os.waitpid reports a child killed by SIGKILL
        time.sleep(pause)
        pause = min(pause * 2, 0.02)
