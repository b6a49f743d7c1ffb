"""The paper convention's streaming path: half power accumulated, polar average as one operator on the half.

Checked against (1) the one-shot path (full ``fft2``, ``fftshift``, four bilinear
gathers on the full square), (2) an explicit loop over radii and angles written
here from the paper's recipe, (3) analytic truths (a constant spectrum averages
to itself; white noise lies flat at ``s^2 sigma^2``; Parseval for the rebuilt
square), and (4) mutations of the method (nearest instead of bilinear taps, no
Hermitian fold) that these checks must reject.
"""

import math

import numpy as np
import pytest

from ese_toolkit import spectra as S
from ese_toolkit.analysis import analyze
from ese_toolkit.spectra import full_from_streaming, power_spectrum, radial_average, streaming_terms

SHAPES = [(1, 1), (2, 2), (3, 3), (4, 4), (1, 5), (16, 16), (17, 17), (31, 48), (48, 31), (20, 33), (64, 64), (65, 65)]


def _render_error(rng, shape, dtype=np.float64):
    """Renderer-like error: skewed, zero-inflated samples with two fireflies, minus their expectation."""
    x = rng.gamma(0.4, 2.0, shape) * (rng.random(shape) < 0.7)
    x.flat[rng.integers(x.size, size=2)] += 50.0
    return (x - 0.56).astype(dtype)


def _explicit_paper_radial(e):
    """The paper's recipe, one polar sample at a time (independent of ese_toolkit.spectra)."""
    e = np.asarray(e, dtype=np.float64)
    e = e[:, :, None] if e.ndim == 2 else e
    h, w = e.shape[:2]
    s = min(h, w)
    sq = e[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    power = np.mean(np.abs(np.fft.fft2(sq, axes=(0, 1))) ** 2, axis=2)
    c = s // 2
    shifted = np.array([[power[(y - c) % s, (x - c) % s] for x in range(s)] for y in range(s)])
    out = []
    for r in range((s - 1) // 2 + 1):
        acc = 0.0
        for a in range(4 * s):
            th = 2 * math.pi * a / (4 * s)
            y = min(max(c + r * math.sin(th), 0.0), s - 1.0)
            x = min(max(c + r * math.cos(th), 0.0), s - 1.0)
            i, j = min(int(math.floor(y)), max(s - 2, 0)), min(int(math.floor(x)), max(s - 2, 0))
            ty, tx = y - i, x - j
            i1, j1 = min(i + 1, s - 1), min(j + 1, s - 1)
            acc += (
                shifted[i, j] * (1 - ty) * (1 - tx)
                + shifted[i, j1] * (1 - ty) * tx
                + shifted[i1, j] * ty * (1 - tx)
                + shifted[i1, j1] * ty * tx
            )
        out.append(acc / (4 * s))
    return np.array(out)


def _matches_explicit(e) -> bool:
    return np.allclose(streaming_terms(e, "paper")[1], _explicit_paper_radial(e), rtol=1e-10, atol=0)


@pytest.fixture
def fresh_operator():
    """Clear the cached polar grids and operators before and after a test that patches them."""
    S._paper_half_operator.cache_clear()
    S._polar_weights.cache_clear()
    yield
    S._paper_half_operator.cache_clear()
    S._polar_weights.cache_clear()


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("channels", [None, 1, 3])
def test_streaming_equals_one_shot_path(rng, shape, channels):
    e = _render_error(rng, shape if channels is None else (*shape, channels))
    half, radial = streaming_terms(e, "paper")
    s = min(shape)
    assert half.shape == (s, s // 2 + 1)
    full = power_spectrum(e, convention="paper")
    np.testing.assert_allclose(radial, radial_average(full, convention="paper"), rtol=1e-12, atol=0)
    np.testing.assert_allclose(full_from_streaming(half, shape[1], "paper"), full, rtol=1e-12, atol=0)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(1, 1), (2, 3), (3, 3), (8, 8), (9, 9), (9, 12), (13, 10)])
@pytest.mark.parametrize("channels", [None, 3])
def test_streaming_matches_explicit_recipe(rng, shape, channels, dtype):
    e = _render_error(rng, shape if channels is None else (*shape, channels), dtype)
    np.testing.assert_allclose(streaming_terms(e, "paper")[1], _explicit_paper_radial(e), rtol=1e-10, atol=0)
    assert _matches_explicit(e)


@pytest.mark.parametrize("s", [8, 9])
def test_nearest_taps_are_rejected(rng, s, monkeypatch, fresh_operator):
    """Sampling the nearest bin instead of interpolating bilinearly fails the explicit check."""
    e = _render_error(rng, (s, s))
    assert _matches_explicit(e)
    bilinear = S._polar_taps

    def nearest(size, radii):
        tx, ty, *rest = bilinear(size, radii)
        return (np.round(tx), np.round(ty), *rest)

    monkeypatch.setattr(S, "_polar_taps", nearest)
    S._paper_half_operator.cache_clear()
    assert not _matches_explicit(e)


@pytest.mark.parametrize("s", [8, 9])
def test_missing_hermitian_fold_is_rejected(rng, s, monkeypatch, fresh_operator):
    """Reading the right half of the square from the stored columns, unmirrored, fails the explicit check."""
    e = _render_error(rng, (s, s))
    k = s // 2 + 1
    u = (np.arange(s) - s // 2) % s
    monkeypatch.setattr(S, "_half_fold", lambda size: u[:, None] * k + np.minimum(u, k - 1)[None, :])
    assert not _matches_explicit(e)


@pytest.mark.parametrize("s", [1, 2, 3, 6, 7, 32, 33])
def test_constant_half_averages_to_the_constant(s):
    """Every polar sample is a convex combination of bins: a flat spectrum stays flat."""
    half = np.full((s, s // 2 + 1), 2.5)
    np.testing.assert_allclose(S._radial_paper_half(half), 2.5, rtol=1e-13)
    bins, w, starts = S._paper_half_operator(s)
    assert starts.size == (s - 1) // 2 + 1 and starts[0] == 0 and np.all(np.diff(starts) > 0)
    assert bins.min() >= 0 and bins.max() < half.size and np.all(w >= 0)


@pytest.mark.parametrize("shape", [(32, 32), (33, 40)])
def test_white_noise_flat_at_s2_sigma2(rng, shape):
    """Unnormalised: E|F|^2 = s^2 Var(e) at every bin for iid errors (skewed, zero-inflated, no fireflies)."""
    s, n = min(shape), 40
    var = 0.4 * 2.0**2 * 0.7 * (1 + 0.4) - (0.4 * 2.0 * 0.7) ** 2  # Var of gamma(0.4, 2) * Bernoulli(0.7)
    acc = 0.0
    for _ in range(n):
        x = rng.gamma(0.4, 2.0, shape) * (rng.random(shape) < 0.7)
        acc = acc + streaming_terms(x - 0.56, "paper")[1]
    r = acc / n / (s * s * var)
    np.testing.assert_allclose(r[3:], 1.0, rtol=0.2)  # 30 seeds: worst 0.098
    assert np.mean(r[1:]) == pytest.approx(1.0, rel=0.08)  # 30 seeds: worst 0.043


@pytest.mark.parametrize("shape", [(16, 16), (17, 17), (15, 22), (24, 19)])
@pytest.mark.parametrize("channels", [1, 3])
def test_accumulated_half_rebuilds_mean_full_square(rng, shape, channels):
    errs = [_render_error(rng, (*shape, channels)) for _ in range(5)]
    half = sum(streaming_terms(e, "paper")[0] for e in errs) / len(errs)
    want = np.mean([power_spectrum(e, convention="paper") for e in errs], axis=0)
    got = full_from_streaming(half, shape[1], "paper")
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    s = min(shape)
    sq = [S._crop_square(e) for e in errs]  # Parseval, unnormalised: sum P = s^2 sum e^2
    assert got.sum() == pytest.approx(s * s * np.mean([np.mean(np.sum(q**2, axis=(0, 1))) for q in sq]), rel=1e-12)
    assert got[s // 2, s // 2] == pytest.approx(np.mean([np.mean(q.sum(axis=(0, 1)) ** 2) for q in sq]), rel=1e-12)


@pytest.mark.parametrize("shape", [(20, 20), (21, 26)])
def test_analyze_paper_equals_per_render_one_shot(rng, shape):
    ref = np.ones(shape)
    renders = [ref + _render_error(rng, shape) for _ in range(6)]
    a = analyze(renders, ref, convention="paper", workers=1, examples=False, warn=False)
    fulls = [power_spectrum(r - ref, convention="paper") for r in renders]
    np.testing.assert_allclose(a.power_image, np.mean(fulls, axis=0), rtol=1e-12, atol=0)
    want = np.vstack([radial_average(p, convention="paper") for p in fulls])
    np.testing.assert_allclose(a.radial, want, rtol=1e-12, atol=0)


def test_nan_propagates_and_bad_convention(rng):
    e = rng.normal(size=(9, 9))
    e[4, 4] = np.nan
    half, radial = streaming_terms(e, "paper")
    assert np.isnan(radial).all() and np.isnan(full_from_streaming(half, 9, "paper")).all()
    with pytest.raises(ValueError, match="normalized"):
        streaming_terms(e, "fancy")
    with pytest.raises(ValueError, match="normalized"):
        full_from_streaming(half, 9, "fancy")
    with pytest.raises(ValueError, match=r"s x \(s//2\+1\)"):
        full_from_streaming(np.ones((9, 9)), 9, "paper")  # a full square, not the half
    with pytest.raises(ValueError, match="half spectrum"):
        full_from_streaming(np.ones((9, 9)), 12, "normalized")


@pytest.mark.parametrize("convention", ["normalized", "paper"])
@pytest.mark.parametrize("shape", [(1, 1), (12, 12), (13, 18), (18, 13, 3)])
def test_radial_spectrum_equals_power_then_radial_average(rng, convention, shape):
    e = _render_error(rng, shape)
    p, radial = S.radial_spectrum(e, convention=convention)
    want = power_spectrum(e, convention=convention)
    np.testing.assert_allclose(p, want, rtol=1e-12, atol=0)
    np.testing.assert_allclose(radial, radial_average(want, convention=convention), rtol=1e-12, atol=0)


@pytest.mark.parametrize("s", [7, 40])
def test_operator_is_deterministic_and_independent_of_blocking(s, monkeypatch, fresh_operator):
    """Rebuilt, or built one radius per block, the operator is the same bit for bit (chunks merge exactly)."""
    first = S._paper_half_operator(s)
    S._paper_half_operator.cache_clear()
    again = S._paper_half_operator(s)
    monkeypatch.setattr(S, "_TAPS_PER_BLOCK", 1)
    S._paper_half_operator.cache_clear()
    single = S._paper_half_operator(s)
    for a, b, c in zip(first, again, single):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
