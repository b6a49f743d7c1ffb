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
def test_shifted_add_fused_equals_numpy(dtype):
    rng = np.random.default_rng(12)
    xs = [rng.lognormal(0, 2, (9, 11, 3)).astype(dtype) for _ in range(6)]
    out = []
    for fused in (True, False):
        k = xs[0].astype(np.float64)
        s, q, tmp = np.zeros_like(k), np.zeros_like(k), np.empty_like(k)
        for x in xs[1:]:
            kernel.shifted_add(x, k, s, q, tmp, fused=fused)
        out.append((s, q))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    d = np.stack(xs[1:]).astype(np.float64) - xs[0]
    np.testing.assert_allclose(out[0][1], (d * d).sum(axis=0), rtol=1e-13)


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
