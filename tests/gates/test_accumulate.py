"""The gate's read-loop arithmetic against its definitions: the tile pyramid, the chunk accumulator, scipy.special."""

import numpy as np
import pytest

from ese_toolkit.gates import check, pixel_moments, tile_means
from ese_toolkit.analysis.read import Skip
from ese_toolkit.gates.accumulate import GateAccumulator, merge_gate, scalar_planes, tile_counts, tile_pyramid, tile_sums
from ese_toolkit.stats import Moments, ShiftedMoments


def _reference_tile_means(y, k):
    """Tile means by loops over the tiles (the definition: edge tiles average the pixels they hold)."""
    h, w, c = y.shape
    out = np.empty(((h + k - 1) // k, (w + k - 1) // k, c))
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = y[i * k : (i + 1) * k, j * k : (j + 1) * k].mean(axis=(0, 1))
    return out


@pytest.mark.parametrize("shape", [(64, 64), (37, 53), (1, 9), (65, 2), (5, 5)])
@pytest.mark.parametrize("c", [1, 3])
def test_tile_pyramid_equals_tile_means(rng, shape, c):
    y = rng.lognormal(0, 2, shape + (c,))  # skewed, fireflies: rounding shows where sums are large
    sizes = (1, 2, 4, 8, 16, 32, 64)
    got = tile_pyramid(y, sizes)
    assert set(got) == set(sizes)
    for k in sizes:
        want = tile_means(y, k)
        assert got[k].shape == want.shape
        np.testing.assert_allclose(got[k], want, rtol=1e-13, atol=0)
        np.testing.assert_allclose(got[k], _reference_tile_means(y, k), rtol=1e-13, atol=0)
    assert got[1] is y


def test_tile_pyramid_sizes_off_the_chain(rng):
    y = rng.gamma(0.3, 1.0, (23, 17, 1))
    got = tile_pyramid(y, (3, 6, 5, 2))  # 6 from 3, 5 and 3 from the image, 2 from 1
    for k in (2, 3, 5, 6):
        np.testing.assert_allclose(got[k], _reference_tile_means(y, k), rtol=1e-13)


def test_tile_counts_match_tile_sums():
    for shape, k in (((7, 9), 2), ((7, 9), 4), ((64, 64), 64), ((3, 3), 5)):
        np.testing.assert_array_equal(tile_counts(shape, k), tile_sums(np.ones(shape + (1,)), k)[0][:, :, 0])


def _renders(rng, n, shape):
    """Renderer-like: zero-inflated, skewed, a few fireflies, one constant region."""
    x = rng.gamma(0.5, 1.0, (n,) + shape) * (rng.random((n,) + shape) > 0.3)
    x[rng.random((n,) + shape) < 1e-3] *= 1e3
    x[:, :3, :3] = 0.25
    return x


def _two_pass(t):
    """Mean, M2 and M3 over the first axis by two passes (the definition)."""
    m = t.mean(axis=0)
    c = t - m
    return m, (c * c).sum(axis=0), (c**3).sum(axis=0)


@pytest.mark.parametrize("third", [True, False])
def test_shifted_chunk_moments_match_two_pass_moments(rng, third):
    x = _renders(rng, 60, (5, 7))
    acc = ShiftedMoments(third=third)
    for xi in x:
        acc.add(xi)
    m = acc.moments()
    mean, m2, m3 = _two_pass(x)
    assert m.n == 60 and m.third == third
    np.testing.assert_allclose(m.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(m.m2, m2, rtol=1e-10, atol=1e-300)
    if third:
        np.testing.assert_allclose(m.m3, m3, rtol=1e-8, atol=1e-12 * np.abs(m3).max())
        assert np.all(m.m3[:3, :3] == 0.0) and np.all(m.m2[:3, :3] == 0.0)  # the constant region: exactly 0, not rounding
    else:
        assert m.m3 is None


def test_accumulator_merged_in_chunks_matches_one_pass_and_keeps_constant_pixels_exact(rng):
    """Chunks of 1, 4 and 7 renders merged by Pébay's formulas equal the two-pass moments; constant pixels stay exactly 0."""
    x = _renders(rng, 12, (9, 11))
    total = None
    for lo, hi in ((0, 1), (1, 5), (5, 12)):
        acc = GateAccumulator(levels=(1, 2), skewness=True, color="luminance")
        for i in range(lo, hi):
            acc.add((x[i],), index=i, name=f"r{i}", digest=str(i))
        r = acc.finish()
        if total is None:
            total = r
        else:
            merge_gate(total, r)
    assert total.index == list(range(12))
    for k in (1, 2):
        t = np.stack([tile_means(xi[:, :, None], k) for xi in x])
        mean, m2, m3 = _two_pass(t)
        m = total.levels[k]
        np.testing.assert_allclose(m.mean, mean, rtol=1e-12)
        np.testing.assert_allclose(m.m2, m2, rtol=1e-10, atol=1e-300)
        np.testing.assert_allclose(m.m3, m3, rtol=1e-8, atol=1e-11 * np.abs(m3).max())
    assert np.all(total.levels[1].m2[:3, :3] == 0.0) and np.all(total.levels[1].m3[:3, :3] == 0.0)
    np.testing.assert_allclose(total.d2, [np.sum((x[i + 1] - x[i]) ** 2) for i in range(11)], rtol=1e-12)


def test_shifted_sums_beat_naive_sums_on_a_large_offset(rng):
    """Data at 1e6 with spread 1e-2: the shift keeps the variance; sum-of-squares would lose every digit."""
    x = 1e6 + rng.normal(0, 1e-2, (200, 4, 4))
    acc = ShiftedMoments(third=True)
    for xi in x:
        acc.add(xi)
    m = acc.moments()
    np.testing.assert_allclose(m.variance, x.var(axis=0, ddof=1), rtol=1e-6)
    from scipy import stats

    np.testing.assert_allclose(m.skewness, stats.skew(x, axis=0, bias=False), rtol=1e-4, atol=1e-6)
    naive = ((x * x).sum(axis=0) - x.sum(axis=0) ** 2 / len(x)) / (len(x) - 1)
    assert np.max(np.abs(naive / x.var(axis=0, ddof=1) - 1)) > 1e-2  # what the shift protects against


def test_accumulator_skips_the_reference_and_wrong_channels(rng):
    acc = GateAccumulator(levels=(1,), skewness=True, color="rgb", n_channels=3, reference_digest="ref")
    planes = tuple(rng.random((4, 5)) for _ in range(3))
    with pytest.raises(Skip, match="is the reference"):
        acc.add(planes, index=0, name="a", digest="ref")
    with pytest.raises(Skip, match="wrong channel count: 2"):
        acc.add(planes[:2], index=1, name="b", digest="b")
    lum = GateAccumulator(levels=(1,), skewness=False, color="luminance")
    with pytest.raises(Skip, match="luminance needs"):
        lum.add(planes[:2], index=1, name="b", digest="b")
    y = acc.add(planes, index=2, name="c", digest="c")
    acc.skip(1, "b", "wrong channel count: 2")
    r = acc.finish()
    assert r.index == [2] and r.skipped == [(1, "b", "wrong channel count: 2")]
    np.testing.assert_array_equal(y, np.stack(planes, axis=-1))
    with pytest.raises(RuntimeError, match="after finish"):
        acc.add(planes, index=3, name="d", digest="d")


def test_moments_merge_rejects_mismatches():
    a, b = Moments(third=True), Moments()
    a.add(np.ones(2))
    b.add(np.ones(2))
    with pytest.raises(ValueError, match="without a third moment"):
        a.merge(b)
    c = Moments(third=True)
    c.add(np.ones(3))
    with pytest.raises(ValueError, match="cannot merge shape"):
        a.merge(c)
    with pytest.raises(ValueError, match="expected shape"):
        a.add(np.ones((3, 2)))


def test_scalar_planes_luminance_and_rgb(rng):
    px = rng.random((4, 5, 3)).astype(np.float32)
    planes = tuple(np.ascontiguousarray(px[:, :, c]) for c in range(3))
    y = scalar_planes(planes, "luminance")
    np.testing.assert_allclose(y[:, :, 0], px.astype(np.float64) @ [0.212671, 0.715160, 0.072169], rtol=1e-15)
    np.testing.assert_array_equal(scalar_planes(planes, "rgb"), px.astype(np.float64))
    with pytest.raises(ValueError, match="luminance needs"):
        scalar_planes(planes[:2], "luminance")


def test_pixel_moments_on_renders_matches_two_pass(rng):
    x = _renders(rng, 30, (13, 21))
    pm = pixel_moments(x, tile=1, also_tiles=(2, 4), skewness=True)
    for k in (1, 2, 4):
        m, v, _ = pm.at_tile(k)
        t = np.stack([tile_means(xi[:, :, None], k) for xi in x])
        np.testing.assert_allclose(m, t.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(v, t.var(axis=0, ddof=1), rtol=1e-9, atol=1e-300)


def test_special_functions_equal_scipy_stats(rng):
    from scipy import special, stats

    t = np.concatenate([rng.normal(0, 3, 200), [0.0, 1e-8, 8.0, 40.0, np.inf]])
    df = np.concatenate([rng.uniform(1, 300, 200), [1.0, 2.0, 19.0, 119.0, 5.0]])
    np.testing.assert_allclose(special.stdtr(df, -np.abs(t)), stats.t.sf(np.abs(t), df), rtol=1e-12, atol=0)
    q = np.concatenate([10.0 ** -rng.uniform(1, 12, 100), [0.005, 0.5]])
    np.testing.assert_allclose(-special.ndtri(q), stats.norm.isf(q), rtol=1e-12, atol=0)
    np.testing.assert_allclose(special.ndtri(q), stats.norm.ppf(q), rtol=1e-12, atol=0)
    np.testing.assert_allclose(special.ndtr(t[:-1]), stats.norm.cdf(t[:-1]), rtol=1e-12, atol=0)
    for d in (1, 2, 7, 29, 500):
        for p in (0.5, 0.975, 0.995, 1 - 1e-9):
            assert special.stdtrit(d, p) == pytest.approx(stats.t.ppf(p, d), rel=1e-12, abs=1e-300)


def test_check_does_not_import_scipy_stats(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from ese_toolkit.gates import check\n"
        "rng = np.random.default_rng(0)\n"
        "ref = np.ones((16, 16))\n"
        "r = check(ref + rng.gamma(2, 0.1, (40, 16, 16)) - 0.2, ref)\n"
        "print(r.verdict, 'scipy.stats' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[-1] == "False", out
    assert out[0] in ("unbiased", "inconclusive")


def test_check_verdicts_unchanged_on_skewed_renders(rng):
    """The fast loop keeps the verdicts: unbiased gamma noise passes, a 5% bias is found."""
    ref = np.full((24, 24), 0.5)
    ok = check(rng.gamma(2.0, 0.25, (60, 24, 24)), ref, alpha=0.01)
    bad = check(1.05 * rng.gamma(2.0, 0.25, (60, 24, 24)), ref, alpha=0.01)
    assert ok.verdict == "unbiased"
    assert bad.verdict == "biased"


@pytest.mark.parametrize("n", [2, 5, 40, 120, 333])
def test_shape_test_equals_scipy_ks_2samp(rng, n):
    from scipy import stats

    from ese_toolkit.gates import shape_test

    for trial in range(6):
        b = rng.gamma(2.0, 1.0, n)
        c = rng.lognormal(0, 0.3 + 0.4 * trial, n) if trial % 2 else 2.0 * rng.gamma(2.0, 1.0, n)
        if trial == 4:
            c = np.round(c, 1) + 0.1  # ties
            b = np.round(b, 1) + 0.1
        want = stats.ks_2samp(b / np.median(b), c / np.median(c)).pvalue
        assert shape_test(b, c) == pytest.approx(want, rel=1e-12, abs=1e-300)
    # unequal sizes go to scipy.stats itself
    b, c = rng.gamma(2.0, 1.0, n + 3), rng.gamma(2.0, 1.0, n)
    assert shape_test(b, c) == stats.ks_2samp(b / np.median(b), c / np.median(c)).pvalue


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("c", [1, 3, 4])
def test_scalar_planes_luminance_is_bit_identical_to_the_analysis(rng, dtype, c):
    from ese_toolkit.analysis.kernel import luminance

    planes = tuple(rng.lognormal(0, 2, (7, 9)).astype(dtype) for _ in range(c))
    got = scalar_planes(planes, "luminance")
    assert got.shape == (7, 9, 1) and got.dtype == np.float64
    np.testing.assert_array_equal(got[:, :, 0], luminance(planes))
    strided = tuple(p[:, ::2] for p in planes)  # not contiguous: the numpy path
    np.testing.assert_array_equal(scalar_planes(strided, "luminance")[:, :, 0], luminance(strided))


@pytest.mark.parametrize("color", ["luminance", "rgb"])
def test_pixel_moments_from_exr_files_matches_an_independent_computation(tmp_path, rng, color):
    """The planar read path on real files: moments, digests, pair differences and skips against numpy on the decoded pixels."""
    from ese_toolkit.independence import pixel_digest
    from ese_toolkit.io import read_image, write_exr

    ref = np.full((11, 13, 3), 0.3, np.float32)
    for i in range(12):
        px = ref + (rng.exponential(0.2, ref.shape) * (rng.random(ref.shape) < 0.4)).astype(np.float32)
        write_exr(tmp_path / f"r_{i:02d}.exr", px)
    (tmp_path / "r_03.exr").write_bytes(b"not an exr")
    write_exr(tmp_path / "r_07.exr", np.ones((5, 5, 3), np.float32))  # wrong size
    pm = pixel_moments(tmp_path, color=color, tile=1, also_tiles=(2, 4), skewness=True)
    good = [f"r_{i:02d}.exr" for i in range(12) if i not in (3, 7)]
    assert list(pm.names) == good
    assert [nm for nm, _ in pm.skipped] == ["r_03.exr", "r_07.exr"] and "wrong size" in pm.skipped[1][1]
    px = np.stack([read_image(tmp_path / nm).pixels.astype(np.float64) for nm in good])
    y = px @ [0.212671, 0.715160, 0.072169] if color == "luminance" else px
    y = y[..., None] if color == "luminance" else y
    for k in (1, 2, 4):
        m, v, g = pm.at_tile(k)
        t = np.stack([tile_means(yi, k) for yi in y])
        np.testing.assert_allclose(m, t.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(v, t.var(axis=0, ddof=1), rtol=1e-9, atol=1e-18)
        c = t - t.mean(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            n = len(good)
            g_ref = np.sqrt(n * (n - 1)) / (n - 2) * (c**3).mean(axis=0) / (c**2).mean(axis=0) ** 1.5
        np.testing.assert_allclose(g[np.isfinite(g_ref)], g_ref[np.isfinite(g_ref)], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(pm.image_means, y.mean(axis=(1, 2)), rtol=1e-12)
    assert pm.digests == tuple(pixel_digest(read_image(tmp_path / nm).pixels) for nm in good)
    np.testing.assert_allclose(pm.pair_sq_diff, [np.sum((y[i + 1] - y[i]) ** 2) for i in range(len(good) - 1)], rtol=1e-12)
    assert pm.min_value == pytest.approx(y.min()) and pm.max_value == pytest.approx(y.max())


@pytest.mark.parametrize("color, c", [("luminance", 3), ("rgb", 3), ("luminance", 1)])
def test_accumulator_fused_pixel_level_equals_the_level_by_level_definition(rng, color, c):
    """The one-pass pixel level (shifted sums, extremes, 2 x 2 means) gives the bits of ShiftedMoments fed level by level."""
    planes = [tuple(rng.gamma(0.5, 1.0, (13, 21)) for _ in range(c)) for _ in range(6)]
    levels = (1, 2, 4, 8)
    acc = GateAccumulator(levels=levels, skewness=True, color=color)
    ref = {k: ShiftedMoments(third=True) for k in levels}
    lo, hi = np.inf, -np.inf
    for i, pl in enumerate(planes):
        y = acc.add(pl, index=i, name=str(i), digest=str(i))
        for k, tm in tile_pyramid(scalar_planes(pl, color), levels).items():
            ref[k].add(tm)
        lo, hi = min(lo, y.min()), max(hi, y.max())
    r = acc.finish()
    assert (r.lo, r.hi) == (lo, hi)
    for k in levels:
        want = ref[k].moments()
        for a, b in ((r.levels[k].mean, want.mean), (r.levels[k].m2, want.m2), (r.levels[k].m3, want.m3)):
            np.testing.assert_array_equal(a, b)
