"""prefetch: the caller's order, failures handed over, early stops that leave no thread behind."""

import threading
import time

import numpy as np
import pytest

from ese_toolkit.prefetch import Failed, prefetch


@pytest.mark.parametrize("depth", [0, 1, 2, 5])
def test_order_and_failures(depth):
    got = list(prefetch(lambda v: 12 // v, [1, 0, 3, 4, 0, 6], depth=depth))
    assert [x for x, _ in got] == [1, 0, 3, 4, 0, 6]
    assert [y if not isinstance(y, Failed) else "F" for _, y in got] == [12, "F", 4, 3, "F", 2]
    assert isinstance(got[1][1].error, ZeroDivisionError)


def test_work_runs_ahead_in_another_thread():
    seen = []

    def work(v):
        seen.append((v, threading.current_thread().name))
        return v

    it = prefetch(work, range(6), depth=2)
    assert next(it) == (0, 0)
    time.sleep(0.2)
    assert len(seen) >= 3  # the first item and at least two ahead, while the caller held item 0
    assert {name for _, name in seen} == {"ese-prefetch"}
    assert [x for x, _ in it] == [1, 2, 3, 4, 5]


def test_an_early_stop_ends_the_thread():
    before = threading.active_count()
    calls = []
    gen = prefetch(lambda v: calls.append(v) or v, range(10**6), depth=2)
    for x, _ in gen:
        if x == 3:
            break
    gen.close()
    deadline = time.monotonic() + 2
    while threading.active_count() > before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert threading.active_count() == before
    assert len(calls) < 20  # it stopped, it did not run through a million items


def test_a_failing_iterator_raises_in_the_caller():
    def items():
        yield 1
        raise OSError("listing failed")

    out = []
    with pytest.raises(OSError, match="listing failed"):
        for x, y in prefetch(lambda v: v, items()):
            out.append(y)
    assert out == [1]


def test_pixel_moments_equal_without_prefetch(monkeypatch, tmp_path, rng):
    """The gates' read loop gives the same bits whether the next renders are decoded ahead or not."""
    import ese_toolkit.gates.stream as gates_stream
    import ese_toolkit.prefetch as pf
    from ese_toolkit.io import write_exr

    ref = rng.random((20, 24, 3))
    for i in range(9):
        write_exr(tmp_path / f"r_{i}.exr", ref + rng.gamma(0.5, 0.2, ref.shape) - 0.1)
    (tmp_path / "r_9.exr").write_bytes(b"broken")
    y = np.asarray(ref @ np.array([0.2126, 0.7152, 0.0722]))[:, :, None]
    a = gates_stream.pixel_moments(tmp_path, also_tiles=(2, 4), skewness=True, reference=y)
    import ese_toolkit.analysis.decoded as stream  # the stream's decode stage (the gates' chunks read through it) decodes ahead

    monkeypatch.setattr(stream, "prefetch", lambda f, items: pf.prefetch(f, items, depth=0))
    b = gates_stream.pixel_moments(tmp_path, also_tiles=(2, 4), skewness=True, reference=y)
    assert a.n == b.n == 9 and a.skipped == b.skipped and len(a.skipped) == 1
    for x, z in ((a.mean, b.mean), (a.variance, b.variance), (a.skewness, b.skewness), (a.pair_sq_diff, b.pair_sq_diff)):
        assert np.array_equal(x, z)
    assert a.digests == b.digests and a.names == b.names


class _Handle:
    """A task handle that finishes when the test says so (out of submission order)."""

    def __init__(self, value):
        self.value, self.done = value, False

    def result(self):
        if not self.done:
            raise AssertionError("waited on an unfinished handle")
        return self.value


def test_task_window_bounded_in_order_and_retried():
    """TaskWindow (both executors' window): never more than `limit` in flight, results in task order, a resubmitted window re-run."""
    from ese_toolkit.prefetch import RETRY, TaskWindow

    submitted, in_flight, most = [], set(), [0]

    def submit(t):
        submitted.append(t)
        in_flight.add(t)
        most[0] = max(most[0], len(in_flight))
        return _Handle(t * t)

    crashed = []

    def wait(task, h):
        # finish the handles newest first: completion order is not the hand-over order
        for _, other in reversed(win.pending):
            other.done = True
        if task == 4 and not crashed:  # a "worker died" on task 4: the window is submitted again
            crashed.append([t for t, _ in win.pending])
            win.resubmit([t for t, _ in win.pending])
            return RETRY
        in_flight.discard(task)
        return h.result()

    sizes = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    seen = []
    win = TaskWindow(range(10), submit, limit=3)
    out = list(win.results(wait, progress=seen.append, sizes=sizes))
    assert out == [t * t for t in range(10)]
    assert most[0] == 3  # bounded
    assert crashed == [[4, 5, 6]] and submitted.count(4) == 2 and submitted.count(3) == 1
    assert seen == sizes  # progress once per task handed on, not per retry
    assert win.pending == type(win.pending)() and win.handles() == []
    with pytest.raises(ValueError, match="at least 1"):
        TaskWindow([], submit, limit=0)
