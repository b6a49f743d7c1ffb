"""Figures drawn on two cores (a forked child draws half): the same files, and a failing child costs nothing."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from ese_toolkit import plots
from ese_toolkit.analysis import analyze
from ese_toolkit.errors import InputError
from ese_toolkit.plots import fork

needs_fork = pytest.mark.skipif(not fork.can_fork(), reason="needs os.fork and two usable cores")


@pytest.fixture(scope="module")
def noise():
    rng = np.random.default_rng(3)
    ref = np.ones((24, 32))
    renders = [ref + rng.gamma(0.4, 0.2, ref.shape) - 0.08 for _ in range(10)]
    return analyze(renders, ref, name="gamma noise", workers=1, examples=True)


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@needs_fork
def test_two_workers_write_the_same_files_as_one(noise, tmp_path):
    one = plots.save_analysis_plots(noise, tmp_path / "one", workers=1)
    two = plots.save_analysis_plots(noise, tmp_path / "two", workers=2)
    assert [p.name for p in one] == [p.name for p in two] == [f"{k}.png" for k in plots.ANALYSIS_PLOTS]
    assert _files(tmp_path / "one") == _files(tmp_path / "two")  # byte for byte
    svg = plots.save_analysis_plots(noise, tmp_path / "svg", formats=("svg", "png"), kinds=("mse", "ese"))
    assert [p.name for p in svg] == ["mse.svg", "mse.png", "ese.svg", "ese.png"]
    assert all(p.stat().st_size > 1000 for p in svg)


@needs_fork
@pytest.mark.parametrize("how", ["raises", "killed", "hangs"])
def test_a_failing_child_is_redrawn_here(noise, tmp_path, monkeypatch, how):
    kinds = ("ese", "mse", "convergence")  # light ones: a hanging child is given 1 s, or 10 times this process' part
    parent = os.getpid()
    monkeypatch.setattr(fork, "CHILD_TIMEOUT", 1.0)
    real = plots.save.make_figure
    drawn_here = []

    def flaky(kind, items, **kw):
        if os.getpid() != parent:
            if how == "killed":
                os.kill(os.getpid(), signal.SIGKILL)
            if how == "hangs":
                time.sleep(60)
            raise RuntimeError("the child fails")
        drawn_here.append(kind)
        return real(kind, items, **kw)

    monkeypatch.setattr(plots.save, "make_figure", flaky)
    paths = plots.save_analysis_plots(noise, tmp_path / "out", workers=2, kinds=kinds)
    assert sorted(drawn_here) == sorted(kinds)  # the child's part too, after it failed
    monkeypatch.setattr(plots.save, "make_figure", real)
    plots.save_analysis_plots(noise, tmp_path / "ref", workers=1, kinds=kinds)
    assert _files(tmp_path / "out") == _files(tmp_path / "ref")
    assert [p.name for p in paths] == [f"{k}.png" for k in kinds]


@needs_fork
def test_an_error_here_stops_the_child_and_is_raised(noise, tmp_path, monkeypatch):
    parent = os.getpid()
    real = plots.save.make_figure
    real_fork = os.fork
    children = []

    def recording_fork():
        pid = real_fork()
        if pid:
            children.append(pid)
        return pid

    def broken_here(kind, items, **kw):
        if os.getpid() == parent:
            raise RuntimeError("drawing failed in the caller")
        return real(kind, items, **kw)

    monkeypatch.setattr(plots.save, "make_figure", broken_here)
    monkeypatch.setattr(os, "fork", recording_fork)
    with pytest.raises(RuntimeError, match="caller"):
        plots.save_analysis_plots(noise, tmp_path / "out", workers=2)
    assert len(children) == 1
    with pytest.raises(ChildProcessError):
        os.waitpid(children[0], os.WNOHANG)  # stopped and reaped: no child left behind


def test_split_by_cost_balances_and_keeps_order():
    kinds = list(plots.ANALYSIS_PLOTS)
    a, b = fork.split_by_cost(kinds, fork.KIND_COST.get)
    assert sorted(a + b) == sorted(kinds) and a and b
    assert a == [k for k in kinds if k in a] and b == [k for k in kinds if k in b]
    ca, cb = sum(fork.KIND_COST[k] for k in a), sum(fork.KIND_COST[k] for k in b)
    assert abs(ca - cb) <= max(fork.KIND_COST.values())  # greedy: within one item of even
    assert fork.split_by_cost(["x"], lambda k: 1.0) == (["x"], [])


def test_one_worker_never_forks_and_bad_workers_are_refused(noise, tmp_path, monkeypatch):
    def no_fork():
        raise AssertionError("forked with workers=1")

    monkeypatch.setattr(fork.os, "fork", no_fork)
    assert len(plots.save_analysis_plots(noise, tmp_path, workers=1, kinds=("mse", "ese"))) == 2
    monkeypatch.setattr(fork, "can_fork", lambda: False)  # Windows, one core: drawn here
    assert len(plots.save_analysis_plots(noise, tmp_path, workers=2, kinds=("mse", "ese"))) == 2
    for bad in (0, 1.5, "2", True):
        with pytest.raises(InputError, match="workers"):
            plots.save_analysis_plots(noise, tmp_path, workers=bad)


@needs_fork
def test_called_from_a_thread(noise, tmp_path, monkeypatch):
    """Signals can only be set from the main thread: the child still draws its part from another thread's call."""
    import threading

    parent = os.getpid()
    real = plots.save.make_figure
    drawn_here = []

    def recording(kind, items, **kw):
        if os.getpid() == parent:
            drawn_here.append(kind)
        return real(kind, items, **kw)

    monkeypatch.setattr(plots.save, "make_figure", recording)
    out = []
    t = threading.Thread(target=lambda: out.append(plots.save_analysis_plots(noise, tmp_path, workers=2)))
    t.start()
    t.join()
    assert len(out[0]) == len(plots.ANALYSIS_PLOTS) and all(p.is_file() for p in out[0])
    assert 0 < len(drawn_here) < len(plots.ANALYSIS_PLOTS)  # the child drew the rest
