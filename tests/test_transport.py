"""How results travel: array files, scratch files in /dev/shm, pass 1's scalar images for pass 2 (issue 12).

Every shortcut must give the numbers of the plain path bit for bit.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis import core
from ese_toolkit.arrayfile import read_arrays, write_arrays
from ese_toolkit.io import write_exr
from ese_toolkit.io.image import Image

KEYS = ("mse", "radial", "std_image", "mean_image", "sdpp_image", "power_image", "time_s", "spp", "pair_index", "pair_sq_diff", "error_variance_sum", "digests")


def _same(a, b):
    assert a.files == b.files and a.skipped == b.skipped
    for k in KEYS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_array_file_round_trip(tmp_path):
    arrays = {
        "f": np.arange(12.0).reshape(3, 4),
        "scalar": np.asarray(7),
        "empty": np.empty((0, 5)),
        "names": np.array(["a", "bcd", ""]),
        "f32": np.linspace(0, 1, 7, dtype=np.float32),
        "strided": np.arange(20).reshape(4, 5)[:, ::2],
        "flags": np.array([True, False]),
    }
    p = write_arrays(tmp_path / "x.arr", arrays)
    got = read_arrays(p)
    assert set(got) == set(arrays)
    for k, v in arrays.items():
        assert got[k].dtype == v.dtype and got[k].shape == v.shape, k
        np.testing.assert_array_equal(got[k], v)
    assert not got["f"].flags.writeable  # mapped, read-only
    assert int(got["f"].ctypes.data) % 64 == 0  # aligned


def test_array_file_refuses_objects_and_damage(tmp_path):
    with pytest.raises(TypeError, match="cannot be stored"):
        write_arrays(tmp_path / "o.arr", {"o": np.array([object()])})
    p = write_arrays(tmp_path / "x.arr", {"a": np.arange(1000.0)})
    data = p.read_bytes()
    (tmp_path / "t.arr").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated"):
        read_arrays(tmp_path / "t.arr")
    (tmp_path / "m.arr").write_bytes(b"PK\x03\x04" + data[4:])
    with pytest.raises(ValueError, match="magic"):
        read_arrays(tmp_path / "m.arr")
    assert not list(tmp_path.glob(".*.tmp"))  # writes are atomic


def test_image_planes_and_pixels_agree():
    px = np.random.default_rng(0).random((3, 5, 4)).astype(np.float32)
    img = Image.from_pixels(px, ("R", "G", "B", "A"))
    assert img.pixels is px and all(p.flags.c_contiguous for p in img.planes)
    np.testing.assert_array_equal(Image(img.planes, img.channels).pixels, px)
    assert (img.height, img.width) == (3, 5)


def _set(folder: Path, n: int = 26, seed: int = 5, shape=(12, 18)) -> Path:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True)
    base = 0.5 + 0.2 * np.sin(np.arange(shape[1]) / 3.0)[None, :, None] * np.ones((*shape, 3))
    for i in range(n):
        noise = rng.gamma(0.4, 0.3, (*shape, 3)) * (rng.random((*shape, 1)) < 0.6)  # skewed, zero-inflated
        write_exr(folder / f"r_{i:03d}.exr", (base + noise - 0.05).astype(np.float32))
    (folder / "r_007.exr").write_bytes(b"broken")  # skipped in both passes, for the same reason
    return folder


@pytest.mark.parametrize("kw", [{}, {"convention": "paper"}, {"color": "rgb"}, {"relative": True}])
@pytest.mark.parametrize("workers", [1, 2])
def test_reference_less_pass_2_from_the_spill_equals_decoding_again(tmp_path, monkeypatch, kw, workers):
    d = _set(tmp_path / "r")
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    spilled = ese.analyze(d, workers=workers, examples=False, warn=False, **kw)
    assert not list(tmp_path.glob("ese-scalar-*"))  # removed after the run
    monkeypatch.setattr(core, "SPILL_BUDGET", 0)
    plain = ese.analyze(d, workers=workers, examples=False, warn=False, **kw)
    _same(spilled, plain)
    assert spilled.skipped == [("r_007.exr", spilled.skipped[0][1])] and "EXR" in spilled.skipped[0][1]


def test_spill_and_cache_mix_chunk_by_chunk(tmp_path, monkeypatch):
    """Pass 1 chunks from the cache leave no spill: pass 2 decodes those, and the numbers do not change."""
    d = _set(tmp_path / "r", n=40)
    c = tmp_path / "cache"
    first = ese.analyze(d, workers=2, examples=False, warn=False, cache_dir=c)
    write_exr(d / "r_040.exr", np.full((12, 18, 3), 0.55, np.float32))  # appended: the mean, so pass 2, changes
    grown = ese.analyze(d, workers=2, examples=False, warn=False, cache_dir=c)
    assert grown.options["cache"]["reused"] == 0 < first.n
    monkeypatch.setattr(core, "SPILL_BUDGET", 0)
    plain = ese.analyze(d, workers=1, examples=False, warn=False)
    _same(grown, plain)


def test_no_scratch_files_are_left_in_shared_memory(tmp_path, monkeypatch):
    from ese_toolkit.analysis import runner

    made = []
    real = runner._Transport.__init__

    def spy(self, *a, **kw):
        real(self, *a, **kw)
        made.append(self.dir)

    monkeypatch.setattr(runner._Transport, "__init__", spy)
    d = _set(tmp_path / "r", n=30)
    ese.analyze(d, d / "r_000.exr", workers=2, examples=False, warn=False)
    assert made and all(m is not None and not os.path.exists(m) for m in made)


def test_outputs_written_by_the_pool_equal_those_written_here(tmp_path):
    from ese_toolkit import parallel
    from ese_toolkit.io import read_image

    d = _set(tmp_path / "r", n=12)
    a = ese.analyze(d, d / "r_000.exr", workers=2, warn=False)
    assert parallel.submit(int, "7").result() == 7  # the pool is up: the images go through it
    a.save(tmp_path / "pool", plots=False, report=False)
    parallel.shutdown()
    assert parallel.submit(int, "7") is None  # no pool: written here
    a.save(tmp_path / "here", plots=False, report=False)
    names = sorted(p.name for p in (tmp_path / "here").glob("*.exr"))
    assert names == sorted(p.name for p in (tmp_path / "pool").glob("*.exr")) and "error_median.exr" in names
    for nm in names:
        np.testing.assert_array_equal(read_image(tmp_path / "pool" / nm).pixels, read_image(tmp_path / "here" / nm).pixels)


def test_a_transport_that_cannot_be_written_falls_back_to_the_pipe(tmp_path, monkeypatch):
    """A full /dev/shm (or disk) costs speed, never the run."""
    from ese_toolkit.analysis import tasks

    d = _set(tmp_path / "r", n=20)
    plain = ese.analyze(d, d / "r_000.exr", workers=1, examples=False, warn=False)

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(tasks, "write_arrays", full)  # forked workers inherit the patch
    from ese_toolkit import parallel

    parallel.shutdown()
    got = ese.analyze(d, d / "r_000.exr", workers=2, examples=False, warn=False)
    parallel.shutdown()
    _same(got, plain)
