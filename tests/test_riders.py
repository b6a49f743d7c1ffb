"""Riders: accumulators fed from the analysis' own decode give the bits of their own pass, once per file.

Self-convergence riding on ``analyze`` is compared with
:func:`ese_toolkit.rates.self_convergence` (its own pass over the same
files) on 1 and 2 workers and through the cache; ``convergence`` decodes
its largest folder once; a biased set's floor is still found.
"""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis import read
from ese_toolkit.analysis.stages import Riders
from ese_toolkit.io import write_exr
from ese_toolkit.rates import self_convergence

NAMES = [f"r_{i:03d}.exr" for i in range(24)]


def _folder(root: Path, spp: int, *, bias: float = 0.0, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((12, 20, 3), 0.5)
    ref[:, 10:] = 2.0
    write_exr(root / "reference.exr", ref)
    for nm in NAMES:
        noise = rng.gamma(1.0 * spp, 1.0 / spp, ref.shape) - 1.0  # skewed, variance 1/spp
        write_exr(root / "renders" / nm, ref * (1 + bias) + 0.3 * noise)
        (root / "renders" / nm).with_suffix(".json").write_text(f'{{"spp": {spp}}}')
    return root


@pytest.fixture(scope="module")
def biased(tmp_path_factory) -> Path:
    return _folder(tmp_path_factory.mktemp("riders"), 4, bias=0.15, seed=3)


def _ride(folder: Path, **kw):
    riders = Riders({"selfconv": {}})
    an = ese.analyze(folder / "renders", folder / "reference.exr", examples=False, riders=riders, **kw)
    return an, riders.results["selfconv"]


@pytest.mark.parametrize("workers", [1, 2])
def test_riding_self_convergence_is_its_own_pass_bit_for_bit(biased, workers):
    own = self_convergence(biased / "renders", biased / "reference.exr", workers=1)
    _, acc = _ride(biased, workers=workers)
    rode = acc.result()
    assert rode.to_dict() == own.to_dict()
    np.testing.assert_array_equal(rode.mse, own.mse)
    # the floor is the bias put in: b^2 = mean over pixels of (0.15 ref)^2 in luminance, far above 0
    truth = float(np.mean((0.15 * np.where(np.arange(20) < 10, 0.5, 2.0)) ** 2))
    assert rode.levels_off and rode.bias2.low < truth < rode.bias2.high


def test_the_analysis_is_unchanged_by_its_riders(biased):
    plain = ese.analyze(biased / "renders", biased / "reference.exr", examples=False, workers=1)
    an, _ = _ride(biased, workers=1)
    np.testing.assert_array_equal(an.mse, plain.mse)
    np.testing.assert_array_equal(an.radial, plain.radial)
    np.testing.assert_array_equal(an.sdpp_image, plain.sdpp_image)


def test_riders_survive_the_cache(biased, tmp_path):
    own = self_convergence(biased / "renders", biased / "reference.exr", workers=1).to_dict()
    cold_an, cold = _ride(biased, workers=1, cache_dir=tmp_path / "cache")
    warm_an, warm = _ride(biased, workers=1, cache_dir=tmp_path / "cache")
    assert warm_an.options["cache"]["reused"] == len(NAMES)
    assert cold.result().to_dict() == own == warm.result().to_dict()
    # an entry made without riders is not taken for one with them (the riders are in the key)
    plain = tmp_path / "plain"
    ese.analyze(biased / "renders", biased / "reference.exr", examples=False, workers=1, cache_dir=plain)
    an, acc = _ride(biased, workers=1, cache_dir=plain)
    assert an.options["cache"]["reused"] == 0 and acc.result().to_dict() == own


def test_convergence_decodes_each_file_once(tmp_path, monkeypatch):
    folders = [_folder(tmp_path / f"spp{s}", s, seed=s) for s in (1, 2, 4)]
    ref = folders[0] / "reference.exr"
    expected = ese.convergence([f / "renders" for f in folders], reference=ref, budget="spp", workers=1, n_boot=200)
    reads: collections.Counter[str] = collections.Counter()
    decode = read._decode

    def counting(item, **kw):
        reads[str(item.path)] += 1
        return decode(item, **kw)

    monkeypatch.setattr(read, "_decode", counting)
    got = ese.convergence([f / "renders" for f in folders], reference=ref, budget="spp", workers=1, n_boot=200)
    assert len(reads) == 3 * len(NAMES) and set(reads.values()) == {1}
    own = self_convergence(folders[-1] / "renders", ref, workers=1)
    assert got.self_convergence.to_dict() == own.to_dict() == expected.self_convergence.to_dict()


def test_explicit_budgets_ride_on_the_largest_set_only(tmp_path):
    from dataclasses import replace

    from ese_toolkit.analysis.stages import register_rider
    from ese_toolkit.rates.stream import SELFCONV_RIDER

    folders = [_folder(tmp_path / f"spp{s}", s, seed=s) for s in (4, 1)]
    fed: collections.Counter[str] = collections.Counter()

    def counting(acc, item, *rest):
        fed[item.path.parent.parent.name] += 1
        return SELFCONV_RIDER.feed(acc, item, *rest)

    register_rider("selfconv", replace(SELFCONV_RIDER, feed=counting))
    try:
        c = ese.convergence([f / "renders" for f in folders], reference=folders[0] / "reference.exr", budgets=[4, 1], workers=1, n_boot=200)
    finally:
        register_rider("selfconv", SELFCONV_RIDER)
    assert dict(fed) == {"spp4": len(NAMES)}
    assert c.self_convergence.n == len(NAMES)


def test_unknown_rider_is_refused():
    with pytest.raises(ValueError, match="unknown rider 'nope'"):
        Riders({"nope": {}})
    with pytest.raises(TypeError):
        Riders(["selfconv"])


@pytest.mark.dask
def test_riders_on_dask_give_the_same_bits():
    fix = Path(__file__).resolve().parents[1] / "fixtures"
    ref = fix / "cbox_path_spp1" / "reference.exr"
    sets = [fix / f"cbox_path_spp{s}" / "renders" for s in (1, 2, 8)]
    one = ese.convergence(sets, reference=ref, budget="spp", workers=1, n_boot=200)
    on_dask = ese.convergence(sets, reference=ref, budget="spp", dask="local", workers=2, n_boot=200)
    assert on_dask.self_convergence.to_dict() == one.self_convergence.to_dict()
    assert on_dask.to_dict() == one.to_dict()
