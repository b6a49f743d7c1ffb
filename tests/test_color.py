"""Colour modes (ese_toolkit.color.COLOR_MODES): each entry carries its kernel and what the stages need of it."""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit.color import COLOR_MODES, LUMINANCE, ColorMode, to_scalar


def test_luminance_std_bound_is_exact_for_perfectly_correlated_channels():
    """std(Y) <= sum_c w_c s_c, with equality when the channels move together (X_c = a_c Z + b_c, a_c > 0)."""
    rng = np.random.default_rng(3)
    z = rng.normal(size=(200, 4, 5))
    a, b = np.array([0.5, 2.0, 1.5]), np.array([0.1, 0.0, 0.3])
    x = z[..., None] * a + b  # 200 draws of a 4 x 5 x 3 image
    std = x.std(axis=0, ddof=1)
    y = (x @ LUMINANCE).std(axis=0, ddof=1)[:, :, None]
    bound = COLOR_MODES["luminance"].std(std)
    assert bound.shape == (4, 5, 1) and np.allclose(bound, y, rtol=1e-12)
    independent = rng.normal(size=(200, 4, 5, 3)) * a + b  # independent channels: strictly below the bound
    s2 = independent.std(axis=0, ddof=1)
    assert np.all((independent @ LUMINANCE).std(axis=0, ddof=1)[:, :, None] < COLOR_MODES["luminance"].std(s2))
    assert np.array_equal(COLOR_MODES["rgb"].std(std), std)


@pytest.mark.parametrize("name", sorted(COLOR_MODES))
def test_a_mode_is_its_kernel(name):
    mode = COLOR_MODES[name]
    assert isinstance(mode, ColorMode) and mode.name == name
    x = np.random.default_rng(0).random((3, 4, 3))
    got = mode(x)
    w = LUMINANCE
    want = (w[0] * x[..., 0] + w[1] * x[..., 1]) + w[2] * x[..., 2] if name == "luminance" else x  # the one kernel's order
    assert np.array_equal(got.reshape(3, 4, -1), want.reshape(3, 4, -1)) and np.array_equal(to_scalar(x, name), got)
    assert mode.out_channels(None) == (3 if mode.per_channel else 1) and mode.out_channels(4) == (4 if mode.per_channel else 1)
    assert (mode.weights is None) == mode.per_channel


def test_a_new_weighted_mode_is_one_entry(monkeypatch):
    """A weighted-sum mode added to COLOR_MODES runs through the analysis' fused kernel and its fallback with its own weights."""
    from ese_toolkit import analyze

    w = np.array([0.0, 1.0, 0.0])
    green = ColorMode("green", lambda x: x[..., 1:2], w, per_channel=False, mse_over=" (green)", std=lambda s: s[..., 1:2])
    monkeypatch.setitem(COLOR_MODES, "green", green)
    rng = np.random.default_rng(11)
    ref = rng.random((10, 12, 3))
    renders = [ref + rng.normal(0, 0.1, ref.shape) * np.array([3.0, 1.0, 5.0]) for _ in range(6)]
    a = analyze(renders, ref, color="green", workers=1, examples=False)
    truth = np.array([np.mean((r[..., 1] - ref[..., 1]) ** 2) for r in renders])
    assert np.allclose(a.mse, truth, rtol=1e-13, atol=0)
    assert not np.allclose(analyze(renders, ref, workers=1, examples=False).mse, truth)  # luminance weighs the noisy channels
    assert "(green)" in a.summary()["estimators"]["mse"]


def test_reference_and_renders_take_the_one_luminance_bit_for_bit():
    """``to_scalar`` (the reference, the mean image) and the renders' plane kernel give the same bits (issue 18: one luminance)."""
    from ese_toolkit.analysis.kernel import luminance_error, scalar_planes
    from ese_toolkit.color import LUMINANCE, to_scalar

    rng = np.random.default_rng(18)
    px = rng.gamma(0.7, 0.4, (37, 53, 3)).astype(np.float32)
    planes = tuple(np.ascontiguousarray(px[..., c]) for c in range(3))
    ref = to_scalar(px, "luminance")
    np.testing.assert_array_equal(ref, scalar_planes(planes, "luminance"))
    assert not np.array_equal(ref[..., 0], px.astype(np.float64) @ LUMINANCE)  # the old matrix product differs here: the test can see it
    np.testing.assert_array_equal(luminance_error(px, ref), np.zeros((37, 53, 1)))  # a render equal to the reference: exactly no error
