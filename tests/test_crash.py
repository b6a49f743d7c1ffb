"""A worker that dies mid-run costs at most its chunk (issue 12).

The crashing reader (tests/helpers/ese_crash_reader.py) runs only in the pool
workers: ``os.abort()`` on a file named ``*abort*`` (every time) and SIGKILL on
the first read of a file named ``*killonce*``. The numbers must equal a run in
which the aborting file is skipped for an ordinary reason (bit for bit: same
chunks, same merge order) and, to rounding, a run without it.
"""

from __future__ import annotations

import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis import SkipWarning
from ese_toolkit.io import write_exr



def _folder(root: Path, names: list[str], seed: int = 3) -> Path:
    rng = np.random.default_rng(seed)
    ren = root / "renders"
    ren.mkdir(parents=True)
    ref = np.full((16, 20, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for nm in names:
        noise = rng.gamma(0.5, 0.2, (16, 20, 3)) * (rng.random((16, 20, 1)) < 0.7)  # skewed, zero-inflated
        write_exr(ren / nm, ref + noise - 0.07)
    return root


NAMES = [f"r_{i:03d}.exr" for i in range(40)]


def _same(a, b) -> None:
    assert a.files == b.files
    np.testing.assert_array_equal(a.mse, b.mse)
    np.testing.assert_array_equal(a.radial, b.radial)
    np.testing.assert_array_equal(a.mean_image, b.mean_image)
    np.testing.assert_array_equal(a.sdpp_image, b.sdpp_image)
    np.testing.assert_array_equal(a.power_image, b.power_image)
    assert a.expected_mse.value == b.expected_mse.value


def test_sigkill_mid_run_is_retried_and_counted_once(tmp_path, crashing_workers):
    names = list(NAMES)
    names[17] = "r_017_killonce.exr"
    root = _folder(tmp_path / "k", names)
    got = ese.analyze(root / "renders", reference=root / "reference.exr", workers=2, examples=False)
    assert (root / "killed" / "r_017_killonce.exr").is_file()  # the worker really died
    assert got.n == 40 and got.skipped == []
    clean = _folder(tmp_path / "c", names)
    shutil.rmtree(clean / "killed", ignore_errors=True)
    ref = ese.analyze(clean / "renders", reference=clean / "reference.exr", workers=1, examples=False)
    _same(got, ref)


@pytest.mark.parametrize("reference", [True, False])
def test_abort_twice_skips_the_file_with_its_signal(tmp_path, crashing_workers, reference):
    names = list(NAMES)
    names[9] = "r_009_abort.exr"
    root = _folder(tmp_path / "a", names)
    kw = {"reference": root / "reference.exr"} if reference else {}
    with pytest.warns(SkipWarning, match="decoder crashed"):
        got = ese.analyze(root / "renders", workers=2, examples=False, **kw)
    assert got.skipped == [("r_009_abort.exr", f"decoder crashed (signal {int(signal.SIGABRT)})")]
    assert got.n == 39
    # The same set where that file is merely unreadable: the same chunks, so the same bits.
    other = _folder(tmp_path / "b", names)
    (other / "renders" / "r_009_abort.exr").write_bytes(b"not an EXR")
    kw = {"reference": other / "reference.exr"} if reference else {}
    base = ese.analyze(other / "renders", workers=1, examples=False, warn=False, **kw)
    _same(got, base)
    # And a clean run on the remaining files (other chunk boundaries: to rounding).
    (other / "renders" / "r_009_abort.exr").unlink()
    rest = ese.analyze(other / "renders", workers=1, examples=False, **kw)
    assert rest.files == got.files
    np.testing.assert_allclose(got.mse, rest.mse, rtol=1e-12)
    np.testing.assert_allclose(got.expected_mse.value, rest.expected_mse.value, rtol=1e-12)
    np.testing.assert_allclose(got.sdpp_image, rest.sdpp_image, rtol=1e-10)
    np.testing.assert_allclose(got.radial, rest.radial, rtol=1e-10)
