"""The example error images (lowest-, median-, highest-MSE render) read by the pool's workers after the pass:
the bits of one process and of numpy, a pick that cannot be read any more left out, a dead worker's pick read here."""

from __future__ import annotations

from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit import parallel
from ese_toolkit.analysis import core
from ese_toolkit.io import read_image, write_exr

_Y = np.array([0.212671, 0.715160, 0.072169])  # Rec. 709 luminance, as ese_toolkit.color.LUMINANCE


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    rng = np.random.default_rng(11)
    root = tmp_path_factory.mktemp("ex")
    ref = rng.uniform(0.2, 0.8, (18, 26, 3))
    write_exr(root / "reference.exr", ref)
    (root / "renders").mkdir()
    for i in range(9):
        write_exr(root / "renders" / f"r_{i:02d}.exr", ref + rng.gamma(0.5, 0.05 * (1 + i % 4), ref.shape))
    return root


def _numpy_examples(a, root):
    """The three picks and their luminance error images computed here with numpy from the files."""
    order = np.argsort(a.mse, kind="stable")
    picks = {"lowest": order[0], "median": order[len(order) // 2], "highest": order[-1]}
    ref = read_image(root / "reference.exr").pixels.astype(np.float64)
    out = {}
    for k, i in picks.items():
        px = read_image(root / "renders" / a.files[i]).pixels.astype(np.float64)
        out[k] = (px[..., 0] * _Y[0] + px[..., 1] * _Y[1] + px[..., 2] * _Y[2]) - (ref[..., 0] * _Y[0] + ref[..., 1] * _Y[1] + ref[..., 2] * _Y[2])
    return out


def test_pool_examples_are_the_bits_of_one_process_and_the_numpy_errors(folder, monkeypatch):
    one = ese.analyze(folder / "renders", folder / "reference.exr", workers=1)
    real, in_pool = parallel.submit, []
    monkeypatch.setattr(parallel, "submit", lambda *a, **k: in_pool.append(real(*a, **k)) or in_pool[-1])
    two = ese.analyze(folder / "renders", folder / "reference.exr", workers=2)
    assert len(in_pool) == 2 and all(f is not None for f in in_pool)  # two picks went to the workers, one was read here
    assert list(one.examples) == list(two.examples) == ["lowest", "median", "highest"]
    want = _numpy_examples(one, folder)
    for k in one.examples:
        np.testing.assert_array_equal(two.examples[k], one.examples[k])
        np.testing.assert_allclose(np.squeeze(one.examples[k]), want[k], rtol=0, atol=1e-12)
    assert not np.array_equal(one.examples["lowest"], one.examples["highest"])


def _run_examples(a, folder, monkeypatch, submit):
    items = core.items_and_reference(folder / "renders", folder / "reference.exr")[0]
    spec = core.ErrorPass(layer=None, channels=None, transfer=None, shape=(18, 26), n_channels=3,
                          ref_scalar=core.to_scalar(read_image(folder / "reference.exr").pixels, "luminance"), color="luminance",
                          relative=None, convention="normalized", accumulate_pixels=True)
    monkeypatch.setattr(parallel, "submit", submit)
    return core._examples(a, items, list(range(len(items))), spec, 1.0)


def test_a_dead_worker_pick_is_read_here_and_an_unreadable_pick_left_out(folder, tmp_path, monkeypatch):
    a = ese.analyze(folder / "renders", folder / "reference.exr", workers=1)

    def broken(func, *args, **kw):
        f = Future()
        f.set_exception(BrokenProcessPool("a worker died"))
        return f

    got = _run_examples(a, folder, monkeypatch, broken)
    assert list(got) == ["lowest", "median", "highest"]
    for k in got:
        np.testing.assert_array_equal(got[k], a.examples[k])

    def in_worker(func, *args, **kw):  # the pool's path, run in this process
        f = Future()
        try:
            f.set_result(func(*args, **kw))
        except Exception as exc:
            f.set_exception(exc)
        return f

    bad = folder / "renders" / a.files[int(np.argmax(a.mse))]
    saved = bad.read_bytes()
    try:
        bad.write_bytes(b"not an exr any more")
        for submit in (in_worker, lambda *a, **k: None):  # the pool's path and this process' path
            got = _run_examples(a, folder, monkeypatch, submit)
            assert list(got) == ["lowest", "median"]
            np.testing.assert_array_equal(got["median"], a.examples["median"])
    finally:
        bad.write_bytes(saved)
