"""The fused C kernels equal their numpy fallbacks bit for bit, and the kernel equals an independent computation."""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit.analysis import kernel
from ese_toolkit.color import to_scalar

pytestmark = pytest.mark.skipif(not kernel.FUSED, reason="the C kernels are not built")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(7, 5, 3), (16, 33, 4), (1, 1, 3)])
def test_luminance_error_fused_equals_numpy(dtype, shape):
    rng = np.random.default_rng(11)
    px = (rng.gamma(0.4, 2.0, shape) * (rng.random(shape) < 0.8)).astype(dtype)  # skewed, zero-inflated
    px.flat[min(3, px.size - 1)] = 1e30  # a firefly
    ref = rng.random(shape[:2] + (1,))
    a = kernel.luminance_error(px, ref, fused=True)
    b = kernel.luminance_error(px, ref, fused=False)
    assert a.dtype == np.float64 and a.shape == shape[:2] + (1,)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a, to_scalar(px.astype(np.float64), "luminance") - ref, rtol=1e-14)


def test_luminance_error_nan_propagates_and_strided_input():
    px = np.ones((4, 6, 3), np.float32)
    px[1, 2, 0] = np.nan
    ref = np.zeros((4, 6, 1))
    e = kernel.luminance_error(px[:, ::2], ref[:, ::2], fused=True)
    assert np.isnan(e[1, 1, 0]) and np.isfinite(np.delete(e.ravel(), 4)).all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("third", [False, True])
def test_shifted_add_fused_equals_numpy(dtype, third):
    rng = np.random.default_rng(12)
    xs = [rng.lognormal(0, 2, (9, 11, 3)).astype(dtype) for _ in range(6)]
    out = []
    for fused in (True, False):
        k = xs[0].astype(np.float64)
        s, q, c, tmp = np.zeros_like(k), np.zeros_like(k), np.zeros_like(k), np.empty_like(k)
        for x in xs[1:]:
            kernel.shifted_add(x, k, s, q, tmp, c=c if third else None, fused=fused)
        out.append((s, q, c))
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)
    d = np.stack(xs[1:]).astype(np.float64) - xs[0]
    np.testing.assert_allclose(out[0][1], (d * d).sum(axis=0), rtol=1e-13)
    if third:
        np.testing.assert_allclose(out[0][2], (d**3).sum(axis=0), rtol=1e-12)
    else:
        assert not out[0][2].any()


def test_in_place_merge_equals_moments_merge():
    from ese_toolkit.analysis.reduce import Shifted, merge_moments
    from ese_toolkit.stats import Moments

    rng = np.random.default_rng(13)
    parts = []
    for n in (5, 1, 7, 3):
        s = Shifted()
        for _ in range(n):
            s.add(rng.lognormal(0, 1.5, (6, 8, 3)))
        parts.append(s.moments())
    before = [(p.mean.copy(), p.m2.copy()) for p in parts]
    a, b = Moments(), Moments()
    for p in parts:
        a.merge(p)
        merge_moments(b, p)
    assert a.n == b.n == 16
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.m2, b.m2)
    for p, (m, q) in zip(parts, before):  # the merged-in moments are left unchanged
        np.testing.assert_array_equal(p.mean, m)
        np.testing.assert_array_equal(p.m2, q)


def _renders(rng, n, shape, dtype, c=3):
    """Skewed, zero-inflated planes with a firefly: renderer-like values."""
    out = []
    for _ in range(n):
        pl = tuple((rng.gamma(0.4, 2.0, shape) * (rng.random(shape) < 0.8)).astype(dtype) for _ in range(c))
        pl[0].flat[min(2, pl[0].size - 1)] = 1e6
        out.append(pl)
    return out


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(7, 5), (16, 33), (1, 1)])
@pytest.mark.parametrize("c", [1, 3, 4])
def test_luminance_update_fused_equals_numpy_and_an_independent_computation(dtype, shape, c):
    rng = np.random.default_rng(21)
    rs = _renders(rng, 5, shape, dtype, c)
    ref = rng.random(shape + (1,))
    got = []
    for fused in (True, False):
        err = tuple(np.empty(shape + (1,)) for _ in range(3))
        pix = tuple(np.empty(shape + (c,)) for _ in range(3))
        prev, sums, outs = None, [], []
        for i, pl in enumerate(rs):
            out = np.empty(shape + (1,))
            sums.append(kernel.luminance_update(pl, ref, out, prev, err, i == 0, pix, i == 0, fused=fused))
            outs.append(out)
            prev = out
        got.append((outs, sums, err, pix))
    (oa, sa, ea, pa), (ob, sb, eb, pb) = got
    for x, y in zip(oa, ob):
        np.testing.assert_array_equal(x, y)
    for x, y in zip([*ea, *pa], [*eb, *pb]):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(np.array(sa), np.array(sb), rtol=1e-13)
    # independent: float64 stacks
    px = np.stack([np.stack(pl, axis=-1) for pl in rs]).astype(np.float64)
    y = px[..., 0] if c == 1 else to_scalar(px[..., :3].reshape(-1, 1, 3), "luminance").reshape(px.shape[:3])
    e = y[..., None] - ref
    np.testing.assert_allclose(oa, e, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose([s[0] for s in sa], (e * e).sum(axis=(1, 2, 3)), rtol=1e-12)
    np.testing.assert_allclose([s[1] for s in sa[1:]], ((e[:-1] - e[1:]) ** 2).sum(axis=(1, 2, 3)), rtol=1e-12)
    k, s, q = ea
    np.testing.assert_allclose(k + s / len(rs), e.mean(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q - s * s / len(rs), ((e - e.mean(axis=0)) ** 2).sum(axis=0), rtol=1e-9, atol=1e-9)
    k, s, q = pa
    np.testing.assert_allclose(k + s / len(rs), px.mean(axis=0), rtol=1e-12)


def test_all_finite_finds_nan_and_inf_anywhere_in_any_plane():
    for dtype in (np.float32, np.float64):
        base = tuple(np.ones((9, 4099), dtype) for _ in range(3))  # more than one 4096 block
        assert kernel.all_finite(base)
        for bad in (np.nan, np.inf, -np.inf):
            for c, pos in ((0, 0), (2, 9 * 4099 - 1), (1, 4097)):
                pl = tuple(p.copy() for p in base)
                pl[c].flat[pos] = bad
                assert not kernel.all_finite(pl) and not kernel.all_finite(pl, fused=False)
        big = tuple(np.full((3, 3), np.finfo(dtype).max, dtype) for _ in range(3))
        assert kernel.all_finite(big)  # huge but finite values are not "non-finite"


@pytest.mark.parametrize("shape", [(8, 8), (7, 10), (1, 5), (33, 2)])
def test_power_update_equals_streaming_terms(shape):
    from ese_toolkit.spectra import streaming_terms

    rng = np.random.default_rng(22)
    es = [rng.normal(0, 1, shape + (1,)) * rng.gamma(0.5, 1.0, shape + (1,)) for _ in range(4)]
    acc_a = acc_b = None
    for e in es:
        acc_a, ra = kernel.power_update(e, acc_a, convention="normalized")
        acc_b, rb = kernel.power_update(e, acc_b, convention="normalized", fused=False)
        np.testing.assert_allclose(ra, rb, rtol=1e-12)
        p, r = streaming_terms(e, "normalized")
        np.testing.assert_allclose(ra, r, rtol=1e-12)
        assert np.isclose(ra @ np.bincount(kernel.half_annuli(*shape)[0], weights=kernel.half_annuli(*shape)[1]) / e.size, np.mean(e**2))  # Parseval
    np.testing.assert_allclose(acc_a, acc_b, rtol=1e-12)


def test_shifted_moments_fused_equals_numpy():
    rng = np.random.default_rng(23)
    k, s, q = (rng.normal(size=(5, 7, 3)) for _ in range(3))
    q = np.abs(q) * 10
    q.flat[0] = -1e-20  # rounding below zero is clamped
    a = kernel.shifted_moments(k, s, q, 9)
    b = kernel.shifted_moments(k, s, q, 9, fused=False)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert a[1].flat[0] == 0.0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_luminance_of_planes_fused_equals_numpy(dtype):
    rng = np.random.default_rng(26)
    pl = _renders(rng, 1, (17, 9), dtype, 3)[0]
    np.testing.assert_array_equal(kernel.luminance(pl), kernel.luminance(pl, fused=False))
    np.testing.assert_array_equal(kernel.luminance(pl), kernel.scalar_image(np.stack(pl, axis=-1), "luminance")[:, :, 0])


def test_third_moment_finish_and_merge_fused_equal_numpy_and_two_pass():
    """shifted_moments(c=) and merge_into(third=) in C give numpy's bits, and the two-pass moments of the data."""
    from ese_toolkit.stats import Moments, ShiftedMoments

    rng = np.random.default_rng(32)
    x = rng.gamma(0.3, 2.0, (23, 6, 8)) * (rng.random((23, 6, 8)) < 0.7)
    x[:, 0, 0] = 0.125  # constant
    parts = []
    for lo, hi in ((0, 1), (1, 9), (9, 12), (12, 23)):
        acc = ShiftedMoments(third=True)
        for xi in x[lo:hi]:
            acc.add(xi)
        parts.append(acc)
    got = []
    for fused in (True, False):
        total = Moments(third=True)
        for p in parts:
            got_p = kernel.shifted_moments(p.k, p.s, p.q, p.n, c=p.c, fused=fused)
            m = Moments(third=True)
            m.n, (m.mean, m.m2, m.m3) = p.n, got_p
            if total.n == 0:
                total.n, total.mean, total.m2, total.m3 = m.n, m.mean.copy(), m.m2.copy(), m.m3.copy()
                continue
            n = total.n + m.n
            kernel.merge_into(total.mean, total.m2, m.mean, m.m2, total.n * m.n / n, m.n / n, third=(total.m3, m.m3, total.n, m.n),
                              fused=fused)
            total.n = n
        got.append(total)
    for a, b in ((got[0].mean, got[1].mean), (got[0].m2, got[1].m2), (got[0].m3, got[1].m3)):
        np.testing.assert_array_equal(a, b)
    c = x - x.mean(axis=0)
    np.testing.assert_allclose(got[0].mean, x.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(got[0].m2, (c * c).sum(axis=0), rtol=1e-11)
    np.testing.assert_allclose(got[0].m3, (c**3).sum(axis=0), rtol=1e-9, atol=1e-12)
    assert got[0].m2[0, 0] == 0.0 and got[0].m3[0, 0] == 0.0
    whole = Moments(third=True)
    for p in parts:
        whole.merge(p.moments())  # the class path: the same kernels
    np.testing.assert_array_equal(whole.m3, got[0].m3)


@pytest.mark.parametrize("shape", [(7, 5, 1), (16, 33, 1), (1, 1, 1), (6, 9, 3), (5, 4, 2)])
def test_gates_level_fused_equals_numpy_and_its_definition(shape):
    """The gates' pixel level in one C pass: the shifted sums, the extremes and the 2 x 2 block sums and means, bit for bit."""
    from ese_toolkit.gates.accumulate import tile_counts

    rng = np.random.default_rng(41)
    ys = [rng.lognormal(0, 2, shape) * (rng.random(shape) < 0.7) for _ in range(5)]
    counts2 = tile_counts(shape[:2], 2)
    got = []
    for fused in (True, False):
        slots = tuple(np.empty(shape) for _ in range(4))
        rows = [kernel.gates_level(y, slots, i == 0, counts2, fused=fused) for i, y in enumerate(ys)]
        got.append((rows, slots))
    (ra, sa), (rb, sb) = got
    for a, b in zip(sa, sb):
        np.testing.assert_array_equal(a, b)
    for (lo_a, hi_a, s_a, m_a), (lo_b, hi_b, s_b, m_b) in zip(ra, rb):
        assert (lo_a, hi_a) == (lo_b, hi_b)
        np.testing.assert_array_equal(s_a, s_b)
        np.testing.assert_array_equal(m_a, m_b)
    y = ys[-1]
    lo, hi, s2, m2 = got[0][0][-1]
    assert (lo, hi) == (y.min(), y.max())
    np.testing.assert_array_equal(s2, kernel.block_sums2(y))
    h, w = shape[:2]
    for i in range((h + 1) // 2):
        for j in range((w + 1) // 2):
            np.testing.assert_allclose(m2[i, j], y[2 * i : 2 * i + 2, 2 * j : 2 * j + 2].mean(axis=(0, 1)), rtol=1e-14)
    k, s, q, c = got[0][1]
    d = np.stack(ys[1:]) - ys[0]
    np.testing.assert_array_equal(k, ys[0])
    np.testing.assert_allclose(c, (d**3).sum(axis=0), rtol=1e-12, atol=1e-300)
