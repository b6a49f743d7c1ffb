"""The Dask backend: same numbers as one process; a clear error without the extra."""

import sys

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.errors import MissingDependencyError
from ese_toolkit.io import write_exr, write_sidecar

KEYS = ("mse", "radial", "std_image", "mean_image", "sdpp_image", "power_image", "pair_index", "pair_sq_diff", "error_variance_sum")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("dask")
    r = np.random.default_rng(3)
    (root / "renders").mkdir()
    ref = np.full((20, 24, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(50):
        p = root / "renders" / f"r_{i:03d}.exr"
        write_exr(p, ref + r.normal(0, 0.1, ref.shape))
        write_sidecar(p, time_s=1.0 + 0.01 * i, spp=4)
    return root


@pytest.mark.dask
def test_local_cluster_equals_single_process(folder, tmp_path):
    pytest.importorskip("distributed")
    one = ese.analyze(folder, workers=1, examples=False)
    on_dask = ese.analyze(folder, workers=2, dask="local", examples=False, cache_dir=tmp_path / "c")
    for k in KEYS:
        np.testing.assert_allclose(getattr(on_dask, k), getattr(one, k), rtol=1e-9, atol=0, err_msg=k)
    assert on_dask.files == one.files
    # reference-less (two passes), through a Client we own; the cache written on Dask is reused locally
    import distributed

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        free = ese.analyze(folder / "renders", dask=client, examples=False)
        assert client.status == "running"  # a Client passed in is left open
    ref_free = ese.analyze(folder / "renders", workers=1, examples=False)
    for k in KEYS:
        np.testing.assert_allclose(getattr(free, k), getattr(ref_free, k), rtol=1e-9, atol=0, err_msg=k)
    again = ese.analyze(folder, workers=1, examples=False, cache_dir=tmp_path / "c")
    assert again.options["cache"]["reused"] == 50
    for k in KEYS:
        np.testing.assert_array_equal(getattr(again, k), getattr(on_dask, k))
    assert again.digests == on_dask.digests


def test_missing_extra_says_how_to_install(folder, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'ese-toolkit\[dask\]'"):
        ese.analyze(folder, dask="local", examples=False)


def test_bad_dask_value(folder):
    pytest.importorskip("distributed")
    with pytest.raises(ValueError, match="dask must be"):
        ese.analyze(folder, dask=42, examples=False)
