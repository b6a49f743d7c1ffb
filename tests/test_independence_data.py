"""The data the independence assessment reads: digests, D_ab and the error-variance sum.

Checked against an independent computation from the decoded files, with a
duplicated render (same pixels under two names) and a broken one among them.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis import SkipWarning
from ese_toolkit.color import to_scalar
from ese_toolkit.io import read_image, write_exr
from ese_toolkit.parallel import chunk_bounds


def _folder(root, n=30, shape=(14, 22)):
    rng = np.random.default_rng(8)
    (root / "renders").mkdir(parents=True)
    ref = np.full((*shape, 3), 0.4)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        noise = rng.exponential(0.2, (*shape, 3)) * (rng.random((*shape, 1)) < 0.5) - 0.1  # skewed, zero-inflated
        write_exr(root / "renders" / f"r_{i:03d}.exr", ref + noise)
    shutil.copy(root / "renders" / "r_004.exr", root / "renders" / "r_005.exr")  # a duplicate
    (root / "renders" / "r_011.exr").write_bytes(b"broken")
    return root


@pytest.mark.parametrize("reference", [True, False])
@pytest.mark.parametrize("relative", [False, True])
def test_independence_data_matches_an_independent_computation(tmp_path, reference, relative):
    root = _folder(tmp_path / "s")
    kw = {"reference": root / "reference.exr"} if reference else {}
    with pytest.warns(SkipWarning):
        a = ese.analyze(root / "renders", workers=1, examples=False, relative=relative, **kw)
    names = a.files
    assert "r_011.exr" not in names and len(a.digests) == a.n == 29
    imgs = {nm: read_image(root / "renders" / nm).pixels for nm in names}
    y = {nm: to_scalar(imgs[nm].astype(np.float64), "luminance") for nm in names}
    ref = to_scalar(read_image(root / "reference.exr").pixels.astype(np.float64), "luminance") if reference else np.mean([imgs[nm].astype(np.float64) for nm in names], axis=0)
    if not reference:
        ref = to_scalar(ref, "luminance")
    e = {nm: (y[nm] - ref) / (ref + 1e-3) if relative else y[nm] - ref for nm in names}
    # digests: equal exactly for the duplicate, distinct otherwise
    d = dict(zip(names, a.digests))
    assert d["r_004.exr"] == d["r_005.exr"]
    assert len(set(a.digests)) == a.n - 1
    # pairs: consecutive used renders within each chunk (chunks fixed by all names, the broken one included)
    all_names = sorted(p.name for p in (root / "renders").iterdir())
    chunk_of = {all_names[i]: c for c, r in enumerate(chunk_bounds(all_names)) for i in r}
    expected = [(i, i + 1) for i in range(a.n - 1) if chunk_of[names[i]] == chunk_of[names[i + 1]]]
    assert [tuple(p) for p in a.pair_index] == expected
    for (i, j), dab in zip(a.pair_index, a.pair_sq_diff):
        np.testing.assert_allclose(dab, np.sum((e[names[i]] - e[names[j]]) ** 2), rtol=1e-12)
    pairs = [tuple(p) for p in a.pair_index]
    k = pairs.index((names.index("r_004.exr"), names.index("r_005.exr")))  # the duplicate pair (one chunk)
    assert a.pair_sq_diff[k] == 0.0
    stack = np.stack([e[nm] for nm in names])
    np.testing.assert_allclose(a.error_variance_sum, np.var(stack, axis=0, ddof=1).sum(), rtol=1e-10)
    # the pooled correlation the assessment forms is 1 for the duplicate and about 0 elsewhere
    rho = 1 - a.pair_sq_diff / (2 * a.error_variance_sum)
    assert rho[k] == 1.0
    assert abs(np.median(np.delete(rho, k))) < 0.15


def test_independence_data_saved_and_loaded(tmp_path):
    root = _folder(tmp_path / "s")
    a = ese.analyze(root / "renders", reference=root / "reference.exr", workers=1, warn=False)
    out = a.save(tmp_path / "out", plots=False, report=False)
    b = ese.load(out)
    assert b.digests == a.digests
    np.testing.assert_array_equal(b.pair_index, a.pair_index)
    np.testing.assert_array_equal(b.pair_sq_diff, a.pair_sq_diff)
    assert b.error_variance_sum == a.error_variance_sum
    assert a.options["digest_method"] in ("xxh3_128", "blake2b-128")
