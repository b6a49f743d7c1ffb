import numpy as np
import pytest

from ese_toolkit.spectra import power_spectrum, radial_average, radial_frequencies, radial_spectrum

SHAPES = [(32, 32), (33, 33), (31, 48), (48, 64), (17, 9)]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("channels", [None, 1, 3])
def test_parseval_mean_of_spectrum_is_mse(rng, shape, channels):
    e = rng.normal(size=shape if channels is None else (*shape, channels))
    p = power_spectrum(e)
    assert p.shape == shape
    assert p.mean() == pytest.approx(np.mean(e**2), rel=1e-12)


@pytest.mark.parametrize("shape", SHAPES)
def test_normalized_matches_plain_fft2(rng, shape):
    e = rng.normal(size=(*shape, 3))
    ref = np.mean(np.abs(np.fft.fft2(e, axes=(0, 1))) ** 2, axis=2) / (shape[0] * shape[1])
    np.testing.assert_allclose(power_spectrum(e), ref, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("shape", [(64, 64), (48, 80)])
def test_white_noise_is_flat_at_sigma2(rng, shape):
    sigma2 = 0.3
    acc = 0
    for _ in range(40):
        _, r = radial_spectrum(rng.normal(0, np.sqrt(sigma2), shape))
        acc = acc + r
    r = acc / 40
    f = radial_frequencies(*shape)
    assert f[0] == 0 and f.max() >= 0.5
    # Bins away from DC and inside the inscribed circle average many DFT bins:
    # each within 15% of sigma^2 (the corner annuli hold few bins and are noisier).
    inside = (f > 0.02) & (f <= 0.5)
    np.testing.assert_allclose(r[inside], sigma2, rtol=0.15)
    assert np.mean(r) == pytest.approx(sigma2, rel=0.03)


def test_blurred_noise_follows_transfer_function(rng):
    from scipy import ndimage

    n, sigma2, blur = 64, 1.0, 1.5
    acc = np.zeros((n, n))
    for _ in range(60):
        e = ndimage.gaussian_filter(rng.normal(0, 1, (n, n)), blur, mode="wrap")
        acc += power_spectrum(e)
    p = acc / 60
    # Periodic Gaussian filter: |H(f)|^2 = exp(-4 pi^2 blur^2 |f|^2) (truncated kernel, close enough).
    fy = np.fft.fftfreq(n)[:, None]
    fx = np.fft.fftfreq(n)[None, :]
    h2 = np.exp(-4 * np.pi**2 * blur**2 * (fx**2 + fy**2))
    ra, rh = radial_average(p), radial_average(sigma2 * h2)
    keep = rh > 1e-3
    np.testing.assert_allclose(ra[keep], rh[keep], rtol=0.2)


def _paper_reference(e):
    """Independent re-implementation of the paper's polar resampling (scipy.ndimage)."""
    from scipy import ndimage

    s = e.shape[0]
    p = np.abs(np.fft.fftshift(np.fft.fft2(e))) ** 2
    c = s // 2
    out = []
    for r in range((s - 1) // 2 + 1):
        th = 2 * np.pi * np.arange(4 * s) / (4 * s)
        rows, cols = c + r * np.sin(th), c + r * np.cos(th)
        out.append(ndimage.map_coordinates(p, [rows, cols], order=1, mode="nearest").mean())
    return np.array(out)


@pytest.mark.parametrize("s", [16, 31, 32, 45])
def test_paper_convention_matches_independent_polar_resampling(rng, s):
    e = rng.normal(size=(s, s))
    p = power_spectrum(e, convention="paper")
    np.testing.assert_allclose(radial_average(p, convention="paper"), _paper_reference(e), rtol=1e-9)
    f = radial_frequencies(s, s, convention="paper")
    np.testing.assert_allclose(f, np.arange((s - 1) // 2 + 1) / s)
    assert p[s // 2, s // 2] == pytest.approx(e.sum() ** 2)  # DC at s//2, unnormalised


def test_paper_convention_crops_central_square(rng):
    e = rng.normal(size=(20, 30))
    np.testing.assert_allclose(power_spectrum(e, convention="paper"), power_spectrum(e[:, 5:25], convention="paper"))


def test_bad_convention_and_shape():
    with pytest.raises(ValueError, match="normalized"):
        power_spectrum(np.zeros((4, 4)), convention="fancy")
    with pytest.raises(ValueError, match="H x W"):
        power_spectrum(np.zeros(4))


def test_a_new_convention_is_one_registry_entry(monkeypatch, tmp_path):
    """Every convention-dependent step (stream, rebuild, display, load, label) comes from the CONVENTIONS entry."""
    import dataclasses

    import ese_toolkit.spectra as spectra
    from ese_toolkit import analyze, load
    from ese_toolkit.plots.style import power_label

    base = spectra.CONVENTIONS["normalized"]

    def stream(e):
        p, r = base.stream(e)
        return 2.0 * p, 2.0 * r

    twice = dataclasses.replace(base, name="twice", description="2 x normalized", stream=stream, centred=False,
                                power_label="twice the power", annular=False)
    monkeypatch.setitem(spectra.CONVENTIONS, "twice", twice)
    rng = np.random.default_rng(5)
    ref = np.zeros((12, 10))
    renders = [rng.normal(0, 0.3, ref.shape) for _ in range(6)]
    a = analyze(renders, ref, workers=1, examples=False)
    b = analyze(renders, ref, workers=1, examples=False, convention="twice")
    assert np.array_equal(b.radial, 2.0 * a.radial) and np.array_equal(b.power_image, 2.0 * a.power_image)
    assert np.array_equal(b.mse, a.mse) and b.options["convention_description"] == "2 x normalized"
    assert power_label(b) == "twice the power"
    b.save(tmp_path / "b", plots=False, report=False)
    back = load(tmp_path / "b")
    assert np.allclose(back.power_image, b.power_image.astype(np.float32), rtol=0, atol=0)  # display, then stored: the layout round-trips
    assert spectra.convention_of(None) is base and spectra.convention_of("twice") is twice
