"""Self-convergence on the shared stream: the same bits on 1 and 2 workers, with the cache cold and warm, on Dask,
and after a worker is killed; and the floor it measures is the bias put in."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ese_toolkit import parallel
from ese_toolkit.io import write_exr
from ese_toolkit.rates import self_convergence

def _folder(root: Path, names: list[str], bias: float = 0.0) -> Path:
    rng = np.random.default_rng(9)
    (root / "renders").mkdir(parents=True)
    ref = np.full((14, 18, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for nm in names:
        write_exr(root / "renders" / nm, ref + bias + rng.normal(0, 0.2, ref.shape))
    return root


NAMES = [f"r_{i:03d}.exr" for i in range(40)]


def _same(a, b) -> None:
    assert a.to_dict() == b.to_dict()
    np.testing.assert_array_equal(a.mse, b.mse)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return _folder(tmp_path_factory.mktemp("sc"), NAMES, bias=0.05)


def test_workers_cache_and_dask_give_the_same_bits(folder, tmp_path):
    one = self_convergence(folder, workers=1)
    assert len(parallel.chunk_bounds(NAMES)) >= 3 and one.n == 40
    # a constant luminance bias of 0.05 (all channels): b^2 = 0.05^2 within its interval
    assert one.levels_off and one.bias2.low <= 0.05**2 <= one.bias2.high
    _same(self_convergence(folder, workers=2), one)
    _same(self_convergence(folder, workers=2, cache_dir=tmp_path / "c"), one)
    assert (tmp_path / "c" / "prefix-selfconv.arr").is_file()  # the pass's result (the cache writes no chunk entries)
    _same(self_convergence(folder, workers=1, cache_dir=tmp_path / "c"), one)


@pytest.mark.dask
def test_dask_gives_the_same_bits(folder):
    pytest.importorskip("distributed")
    _same(self_convergence(folder, workers=2, dask="local"), self_convergence(folder, workers=1))


def test_a_killed_worker_costs_only_a_retry(tmp_path, crashing_workers):
    names = list(NAMES)
    names[11] = "r_011_killonce.exr"
    got = self_convergence(_folder(tmp_path / "k", names), workers=2)
    assert (tmp_path / "k" / "killed" / "r_011_killonce.exr").is_file()
    _same(got, self_convergence(_folder(tmp_path / "c", names), workers=1))
