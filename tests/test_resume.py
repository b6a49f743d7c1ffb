"""Resumable, incremental analysis: the chunk cache."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ese_toolkit as ese
import ese_toolkit.analysis.runner as runner
from ese_toolkit.analysis.runner import GROUP
from ese_toolkit.io import write_exr, write_sidecar
from ese_toolkit.parallel import chunk_bounds

KEYS = ("mse", "radial", "std_image", "mean_image", "sdpp_image", "power_image", "time_s", "pair_index", "pair_sq_diff", "error_variance_sum", "digests")


def _write(folder, names, shape=(16, 20), seed=0):
    folder.mkdir(parents=True, exist_ok=True)
    for nm in names:
        r = np.random.default_rng([seed, int(re.sub(r"\D", "", nm) or 0)])
        p = folder / nm
        write_exr(p, 0.5 + r.normal(0, 0.1, (*shape, 3)))
        write_sidecar(p, time_s=1.0, spp=4)


def _same(a, b):
    assert a.files == b.files
    for k in KEYS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def _names(lo, hi):
    return [f"r_{i:03d}.exr" for i in range(lo, hi)]


def test_rerun_reuses_everything_and_matches(tmp_path):
    d = tmp_path / "renders"
    _write(d, _names(0, 40))
    ref = np.full((16, 20, 3), 0.5)
    a = ese.analyze(d, ref, workers=1, cache_dir=tmp_path / "c", examples=False)
    assert a.options["cache"]["reused"] == 0
    b = ese.analyze(d, ref, workers=2, cache_dir=tmp_path / "c", examples=False)
    assert b.options["cache"] == {**b.options["cache"], "reused": 40, "total": 40}
    plain = ese.analyze(d, ref, workers=1, examples=False)
    _same(a, plain)
    _same(b, plain)
    c = ese.analyze(d, ref, workers=1, cache_dir=tmp_path / "c", fresh=True, examples=False)
    assert c.options["cache"]["reused"] == 0
    _same(c, plain)


def test_added_changed_and_option_changes(tmp_path):
    d = tmp_path / "renders"
    _write(d, _names(0, 60))
    c = tmp_path / "c"
    ese.analyze(d, workers=1, cache_dir=c, examples=False)  # reference-less: two passes
    # appended renders are folded in; the earlier chunks are reused
    _write(d, _names(60, 70))
    r = ese.analyze(d, workers=1, cache_dir=c, examples=False)
    # the mean (hence the reference) changed, so pass 2 is recomputed; pass 1 is reused up to the last chunk
    _same(r, ese.analyze(d, workers=1, examples=False))
    ref = tmp_path / "ref.exr"
    write_exr(ref, np.full((16, 20, 3), 0.5))
    ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    _write(d, ["r_0305.exr"], seed=1)  # inserted (sorts among the r_03x files)
    _write(d, _names(70, 75))
    r = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    # inside the stored prefixes: merged accumulators cannot be split, so the run resumes from the longest one before it
    assert r.options["cache"]["reused"] < 70 - 24, r.options["cache"]
    _same(r, ese.analyze(d, ref, workers=1, examples=False))
    # a changed file: same name and size, new content
    time.sleep(0.01)
    _write(d, ["r_010.exr"], seed=7)
    r = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    assert r.options["cache"]["reused"] < r.n
    _same(r, ese.analyze(d, ref, workers=1, examples=False))
    # a changed sidecar (render time) invalidates its chunk too
    write_sidecar(d / "r_020.exr", time_s=3.0, spp=4)
    r = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    assert r.options["cache"]["reused"] < r.n
    _same(r, ese.analyze(d, ref, workers=1, examples=False))
    # an option change invalidates everything
    r = ese.analyze(d, ref, workers=1, cache_dir=c, color="rgb", examples=False)
    assert r.options["cache"]["reused"] == 0
    _same(r, ese.analyze(d, ref, workers=1, color="rgb", examples=False))
    # only the last run's state is kept: its prefixes, no chunk entries
    assert not list((c / "chunks").glob("*.arr"))
    assert (c / "prefix-error.arr").is_file()


def test_damaged_entry_is_recomputed(tmp_path):
    d = tmp_path / "renders"
    _write(d, _names(0, 20))
    ref = np.full((16, 20, 3), 0.5)
    c = tmp_path / "c"
    a = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    victim = c / "prefix-error.arr"  # the pass's result: the only entry
    victim.write_bytes(victim.read_bytes()[:100])
    b = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    assert b.options["cache"]["reused"] < 20
    _same(a, b)


def test_cache_inside_the_input_is_refused(tmp_path):
    d = tmp_path / "renders"
    _write(d, _names(0, 4))
    with pytest.raises(ValueError, match="inside the input folder"):
        ese.analyze(d, np.full((16, 20, 3), 0.5), workers=1, cache_dir=d / ".ese-cache")
    assert not (d / ".ese-cache").exists()


def _cli(*args, checkpoint_s=None):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(ese.__file__).parents[1]), os.environ.get("PYTHONPATH", "")])}
    if checkpoint_s is None:
        return [sys.executable, "-m", "ese_toolkit.cli", "analyze", *map(str, args)], env
    code = (f"import sys, ese_toolkit.analysis.runner as r; r.CHECKPOINT_S = {checkpoint_s!r}; sys.argv = ['ese', 'analyze', *sys.argv[1:]]; "
            "from ese_toolkit.cli import main; main()")
    return [sys.executable, "-c", code, *map(str, args)], env


def test_killed_run_resumes_without_recomputing(tmp_path):
    n = 64
    d = tmp_path / "set"
    _write(d / "renders", _names(0, n), shape=(256, 256))
    write_exr(d / "reference.exr", np.full((256, 256, 3), 0.5))
    out = tmp_path / "out"
    # a checkpoint after every group, so one is written well before the end
    cmd, env = _cli(d, "--out", out, "--workers", 1, "--no-plots", "-q", checkpoint_s=0.0)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    prefix = out / ".ese-cache" / "prefix-error.arr"
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and proc.poll() is None and not prefix.is_file():
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert prefix.is_file()
    assert not (out / "summary.json").exists()  # it really was killed part-way
    cmd, env = _cli(d, "--out", out, "--workers", 2, "--no-plots")
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    m = re.search(r"reused (\d+) of (\d+) renders from the cache", r.stderr)
    assert m and 0 < int(m.group(1)) < n and int(m.group(2)) == n, r.stderr
    ese.analyze(d, workers=1).save(tmp_path / "fresh", plots=False, report=False)
    a, b = ese.load(out), ese.load(tmp_path / "fresh")
    assert a.files == b.files and a.n == n
    np.testing.assert_array_equal(a.mse, b.mse)
    np.testing.assert_array_equal(a.radial, b.radial)
    np.testing.assert_array_equal(a.std_image, b.std_image)


def test_cli_no_cache_writes_no_cache(tmp_path):
    from typer.testing import CliRunner

    from ese_toolkit.cli.app import app

    d = tmp_path / "renders"
    _write(d, _names(0, 6))
    r = CliRunner().invoke(app, ["analyze", str(d), "--out", str(tmp_path / "o"), "--workers", "1", "--no-plots", "--no-cache"])
    assert r.exit_code == 0, r.output
    assert not (tmp_path / "o" / ".ese-cache").exists() and "reused" not in r.output
    r = CliRunner().invoke(app, ["analyze", str(d), "--out", str(tmp_path / "o"), "--workers", "1", "--no-plots"])
    assert r.exit_code == 0 and (tmp_path / "o" / ".ese-cache").is_dir() and "reused" not in r.output  # nothing reused: nothing said (issue 19)


def test_the_cache_is_a_few_prefixes_per_pass(tmp_path):
    # Chunk results are not written one by one: a pass's merged result and
    # the prefix of its whole groups before the last chunk, per pass; the
    # cache does not grow with N, and the results stay bit-identical.
    d, c = tmp_path / "renders", tmp_path / "c"
    _write(d, _names(0, 120))
    first = ese.analyze(d, workers=1, cache_dir=c, examples=False)
    chunk_files = list((c / "chunks").glob("*.arr"))
    assert (c / "prefix-error.arr").is_file() and (c / "prefix-mean.arr").is_file()
    assert not chunk_files
    again = ese.analyze(d, workers=2, cache_dir=c, examples=False)
    _same(first, again)
    assert again.options["cache"]["reused"] == 120
    # Appended renders reuse the prefix: only chunks after it are computed.
    ref = tmp_path / "ref.exr"
    write_exr(ref, np.full((16, 20, 3), 0.5))
    base = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    _write(d, _names(120, 130))
    grown = ese.analyze(d, ref, workers=2, cache_dir=c, examples=False)
    assert grown.options["cache"]["reused"] >= 0.6 * 120
    _same(grown, ese.analyze(d, ref, workers=1, examples=False))
    assert base.n == 120 and grown.n == 130


def _count_writes(monkeypatch, folder):
    """Record (kind, bytes) of every array file written under ``folder``: chunk entries and prefixes (this process: workers=1)."""
    import contextlib

    import ese_toolkit.arrayfile as af

    written = []
    atomic = af.atomic_file

    @contextlib.contextmanager
    def counted(path):
        with atomic(path) as f:
            yield f
            size = f.tell()
        if Path(path).is_relative_to(folder):
            written.append(("prefix" if Path(path).name.startswith("prefix-") else "chunk", size))

    monkeypatch.setattr(af, "atomic_file", counted)
    return written


@pytest.mark.parametrize("checkpoint_s", [3600.0, 0.0])
def test_writes_at_checkpoints_not_per_chunk(tmp_path, monkeypatch, checkpoint_s):
    d = tmp_path / "renders"
    _write(d, _names(0, 120))
    ref = np.full((16, 20, 3), 0.5)
    n_chunks = len(chunk_bounds(sorted(p.name for p in d.glob("*.exr"))))
    tail = (n_chunks - 1) // GROUP * GROUP
    assert tail >= 2 * GROUP  # the set is long enough for checkpoints to matter
    monkeypatch.setattr(runner, "CHECKPOINT_S", checkpoint_s)
    written = _count_writes(monkeypatch, tmp_path / "c")
    a = ese.analyze(d, ref, workers=1, cache_dir=tmp_path / "c", examples=False)
    chunks = [b for k, b in written if k == "chunk"]
    prefixes = [b for k, b in written if k == "prefix"]
    assert not chunks  # no chunk has an entry of its own
    # the last whole group and the pass's result; with checkpoints after every group, one per group and the result
    assert len(prefixes) == (2 if checkpoint_s > 60 else tail // GROUP + 1)
    per_chunk = max(prefixes)  # what one entry per chunk wrote, each (the same accumulators)
    assert sum(prefixes) <= (2.2 if checkpoint_s > 60 else tail // GROUP + 1.2) * per_chunk < n_chunks * per_chunk
    _same(a, ese.analyze(d, ref, workers=1, examples=False))
    # a rerun writes nothing and reuses everything
    written.clear()
    b = ese.analyze(d, ref, workers=1, cache_dir=tmp_path / "c", examples=False)
    assert written == [] and b.options["cache"]["reused"] == 120
    _same(a, b)


@pytest.mark.dask
def test_dask_folds_groups_with_a_cache(tmp_path):
    # On Dask with a cache, whole groups are folded remotely (one result per
    # group, merged in the same order) and reach the cache at checkpoints; a
    # local rerun reuses everything; the bits are a plain run's.
    pytest.importorskip("distributed")
    d = tmp_path / "renders"
    _write(d, _names(0, 120))
    ref = np.full((16, 20, 3), 0.5)
    on_dask = ese.analyze(d, ref, workers=2, dask="local", cache_dir=tmp_path / "c", examples=False)
    assert not list((tmp_path / "c" / "chunks").glob("*.arr")) and (tmp_path / "c" / "prefix-error.arr").is_file()
    again = ese.analyze(d, ref, workers=1, cache_dir=tmp_path / "c", examples=False)
    assert again.options["cache"]["reused"] == 120
    plain = ese.analyze(d, ref, workers=1, examples=False)
    _same(on_dask, plain)
    _same(again, plain)


def test_a_cache_that_cannot_be_written_only_costs_its_reuse(tmp_path, monkeypatch):
    import ese_toolkit.analysis.tasks as tasks
    import ese_toolkit.cache as cache

    def full(path, arrays):
        raise OSError(28, "No space left on device")

    d = tmp_path / "renders"
    _write(d, _names(0, 80))
    ref = np.full((16, 20, 3), 0.5)
    monkeypatch.setattr(runner, "CHECKPOINT_S", 0.0)
    monkeypatch.setattr(cache, "write_arrays", full)
    monkeypatch.setattr(tasks, "write_arrays", full)
    with pytest.warns(RuntimeWarning, match="cache not written .*No space left on device.*not be resumable") as caught:
        a = ese.analyze(d, ref, workers=1, cache_dir=tmp_path / "c", examples=False)
    assert sum("cache not written" in str(w.message) for w in caught) == 1  # said once
    _same(a, ese.analyze(d, ref, workers=1, examples=False))
    assert not list((tmp_path / "c").glob("prefix-*.arr"))


def test_a_changed_file_resumes_from_the_longest_prefix_before_it(tmp_path, monkeypatch):
    # With checkpoints after every group, shorter prefixes (about 1/2, 1/4 of
    # the latest) are kept: a file changed in the second half of the set costs
    # the renders after the kept prefix before it, not the whole set.
    from ese_toolkit.cache import thin_prefixes

    monkeypatch.setattr(runner, "CHECKPOINT_S", 0.0)
    d, c = tmp_path / "renders", tmp_path / "c"
    _write(d, _names(0, 120))
    ref = np.full((16, 20, 3), 0.5)
    ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    bounds = chunk_bounds(sorted(p.name for p in d.glob("*.exr")))
    tail = (len(bounds) - 1) // GROUP * GROUP
    kept = sorted(int(p.name.split(".")[1]) for p in c.glob("prefix-error.*.arr"))
    assert kept == sorted(thin_prefixes(range(GROUP, tail + 1, GROUP), len(bounds))) == [4, 8, 16]  # beside the result (18)
    victim = bounds[8][0]  # the first render after the 8-chunk prefix
    time.sleep(0.01)
    _write(d, [f"r_{victim:03d}.exr"], seed=5)
    r = ese.analyze(d, ref, workers=1, cache_dir=c, examples=False)
    before = sum(len(b) for b in bounds[:8])
    assert r.options["cache"]["reused"] >= before, (r.options["cache"], before)
    _same(r, ese.analyze(d, ref, workers=1, examples=False))
    # an option change: no older prefix of the other options survives the next checkpoint
    ese.analyze(d, ref, workers=1, cache_dir=c, color="rgb", examples=False)
    again = ese.analyze(d, ref, workers=1, cache_dir=c, color="rgb", examples=False)
    assert again.options["cache"]["reused"] == 120
