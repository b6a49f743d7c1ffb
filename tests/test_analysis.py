import json

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis import SkipWarning
from ese_toolkit.color import LUMINANCE
from ese_toolkit.errors import InputError
from ese_toolkit.io import write_exr


def _noise(rng, n, shape, sigma):
    return [rng.normal(0.0, sigma, shape) for _ in range(n)]


@pytest.mark.parametrize("shape", [(32, 32), (27, 40)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_white_noise_expected_mse_and_flat_spectrum(rng, shape, dtype):
    sigma2 = 0.04
    renders = [r.astype(dtype) for r in _noise(rng, 60, shape, np.sqrt(sigma2))]
    res = ese.analyze(renders, np.zeros(shape), workers=1)
    e = res.expected_mse
    assert e.low <= sigma2 <= e.high
    assert e.value == pytest.approx(sigma2, rel=0.03)
    mean = res.band("mean")
    inside = (res.frequencies > 0.02) & (res.frequencies <= 0.5)
    np.testing.assert_allclose(mean[inside], sigma2, rtol=0.2)
    # Parseval, per render: the mean of its 2D normalized spectrum is its MSE.
    assert res.power_image.mean() == pytest.approx(res.mse.mean(), rel=1e-10)


def test_against_independent_numpy_computation(rng):
    ref = rng.uniform(0.2, 1.0, (20, 24, 3))
    renders = [ref + rng.normal(0, 0.1, ref.shape) * (1 + 5 * (i % 7 == 0)) for i in range(30)]
    res = ese.analyze(renders, ref, workers=1)
    y = np.stack([r @ LUMINANCE for r in renders]) - ref @ LUMINANCE
    mse = (y**2).mean(axis=(1, 2))
    np.testing.assert_allclose(res.mse, mse, rtol=1e-12)
    assert res.rmse == pytest.approx(np.sqrt(mse.mean()))
    assert res.rmse_sd == pytest.approx(np.std(np.sqrt(mse), ddof=1))
    stack = np.stack(renders)
    np.testing.assert_allclose(res.mean_image, stack.mean(0), rtol=1e-12)
    np.testing.assert_allclose(res.std_image, stack.std(0, ddof=1), rtol=1e-10)
    np.testing.assert_allclose(res.sdpp_image[..., 0], np.sqrt((y**2).mean(0)), rtol=1e-10)
    p = np.abs(np.fft.fft2(y)) ** 2 / (20 * 24)
    np.testing.assert_allclose(res.power_image, p.mean(0), rtol=1e-9)
    # Band 90-100 of 30 renders: sorted indices 27..29.
    top = np.argsort(mse, kind="stable")[27:]
    np.testing.assert_allclose(res.band("90-100"), res.radial[top].mean(0))


def test_rgb_mode_averages_channels(rng):
    ref = np.zeros((8, 8, 3))
    renders = [rng.normal(0, [0.1, 0.2, 0.3], (8, 8, 3)) for _ in range(10)]
    res = ese.analyze(renders, ref, color="rgb", workers=1)
    np.testing.assert_allclose(res.mse, [np.mean(r**2) for r in renders])
    assert res.sdpp_image.shape == (8, 8, 3)


def test_reference_less_uses_the_mean(rng):
    renders = [1 + r for r in _noise(rng, 20, (12, 10), 0.2)]
    res = ese.analyze(renders, workers=1)
    m = np.mean(renders, axis=0)
    np.testing.assert_allclose(res.mse, [np.mean((r - m) ** 2) for r in renders], rtol=1e-10)
    assert res.options["reference"] == "mean of the renders"


def test_expected_mse_scales_as_one_over_n_proxy(rng):
    # Averages of k independent renders have E[MSE]/k: the proxy's 1/N rate.
    base = _noise(rng, 400, (8, 8), 1.0)
    ref = np.zeros((8, 8))
    e1 = ese.analyze(base, ref, workers=1, examples=False).expected_mse
    for k in (2, 4, 8):
        avg = [np.mean(base[i : i + k], axis=0) for i in range(0, 400, k)]
        ek = ese.analyze(avg, ref, workers=1, examples=False).expected_mse
        pred = e1.scaled(1 / k)
        assert ek.low <= pred.high and pred.low <= ek.high


def test_time_normalisation_and_relative(tmp_path, rng):
    ref = np.full((6, 6), 2.0)
    arrs = [ref + rng.normal(0, 0.1, ref.shape) for _ in range(8)]
    paths = []
    for i, a in enumerate(arrs):
        p = tmp_path / f"x_sampleBudget_4_timeBudget_{1 + i}.0.exr"
        write_exr(p, a)
        paths.append(p)
    write_exr(tmp_path / "ref.exr", ref)
    plain = ese.analyze(paths, tmp_path / "ref.exr", time_normalize=False, workers=1)
    timed = ese.analyze(paths, tmp_path / "ref.exr", workers=1)
    assert timed.options["time_normalized"]
    np.testing.assert_allclose(timed.mse, plain.mse, rtol=1e-12)  # the MSE is raw (issue 21)
    np.testing.assert_allclose(timed.radial, plain.radial * 4.5, rtol=1e-12)  # the spectra: x mean time of 1..8 s
    assert timed.mse_x_mean_time.value == pytest.approx(plain.expected_mse.value * 4.5, rel=1e-12)
    assert timed.mean_spp == 4 and "t: 4x4.5s" in timed.caption
    rel = ese.analyze(paths, tmp_path / "ref.exr", relative=True, time_normalize=False, workers=1)
    np.testing.assert_allclose(rel.mse, plain.mse / (2.0 + 1e-3) ** 2, rtol=1e-5)


def test_bad_renders_are_skipped_with_reason(tmp_path, rng):
    ref = np.zeros((8, 8, 3))
    good = [rng.normal(0, 0.1, ref.shape) for _ in range(4)]
    nan = good[0].copy()
    nan[2, 3, 1] = np.nan
    res = None
    with pytest.warns(SkipWarning) as rec:
        res = ese.analyze([*good, nan, np.zeros((7, 8, 3))], ref, workers=1)
    assert res.n == 4
    reasons = dict(res.skipped)
    assert "non-finite" in reasons["array_0004"] and "wrong size" in reasons["array_0005"]
    assert len(rec) == 2


def test_parallel_equals_serial(render_folder):
    a = ese.analyze(render_folder, workers=1)
    b = ese.analyze(render_folder, workers=2)
    np.testing.assert_array_equal(a.mse, b.mse)
    np.testing.assert_array_equal(a.radial, b.radial)
    np.testing.assert_array_equal(a.std_image, b.std_image)


def test_save_and_load_roundtrip(tmp_path, render_folder):
    res = ese.analyze(render_folder, workers=1)
    out = res.save(tmp_path / "out")
    s = json.loads((out / "summary.json").read_text())
    for key in ("n_renders", "n_skipped", "skipped", "width", "height", "reference", "convention", "color", "relative", "time_normalized", "expected_mse", "rmse", "rmse_sd", "time_s", "spp"):
        assert key in s
    assert set(s["expected_mse"]) >= {"value", "low", "high", "confidence", "method"}
    back = ese.load(out)
    np.testing.assert_allclose(back.mse, res.mse)
    np.testing.assert_allclose(back.radial, res.radial)
    np.testing.assert_allclose(back.sdpp_image, res.sdpp_image, rtol=1e-6)
    assert back.expected_mse.value == pytest.approx(res.expected_mse.value)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"convention": "nope"}, "convention"),
        ({"color": "xyz"}, "color"),
        ({"borders": (50, 10)}, "increasing"),
        ({"confidence": 1.5}, "confidence"),
        ({"workers": 0}, "workers"),
    ],
)
def test_argument_errors(rng, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ese.analyze(_noise(rng, 3, (4, 4), 1.0), np.zeros((4, 4)), **kwargs)


def test_too_few_and_bad_reference(rng, tmp_path):
    with pytest.raises(InputError, match="at least 2"):
        ese.analyze([np.zeros((4, 4))], np.zeros((4, 4)))
    with pytest.raises(InputError, match="reference"):
        ese.analyze(_noise(rng, 3, (4, 4), 1.0), np.full((4, 4), np.nan))
    (tmp_path / "r.exr").write_text("junk")
    with pytest.raises(InputError, match="unusable reference"):
        ese.analyze(_noise(rng, 3, (4, 4), 1.0), tmp_path / "r.exr")


def test_firefly_renders_lift_the_top_band_flat(rng):
    # 10% of the renders hold one isolated very bright pixel (a firefly): an
    # impulse has a flat spectrum, so the 90-100 band rises flat over frequency.
    shape, n = (32, 32), 100
    renders = _noise(rng, n, shape, 0.05)
    hot = rng.choice(n, 10, replace=False)
    for i in hot:
        y, x = rng.integers(0, 32, 2)
        renders[i][y, x] += 30.0
    res = ese.analyze(renders, np.zeros(shape), workers=1, examples=False)
    top, below = res.band("90-100"), res.band("80-90")
    assert set(np.argsort(res.mse)[90:]) == set(hot)
    assert np.all(top > 100 * below)
    inside = res.frequencies <= 0.5
    assert np.ptp(top[inside]) / top[inside].mean() < 0.1
    # Flat at the firefly's energy: 30^2 / (H W) per render, plus the noise floor.
    assert top[inside].mean() == pytest.approx(900 / 1024 + 0.0025, rel=0.05)


def test_the_ensemble_table_is_made_on_first_use(render_folder):
    """An analysis that is never tabulated never imports pandas (0.25 s of a fresh process); the table is the same."""
    import subprocess
    import sys

    code = (
        "import sys, ese_toolkit as ese\n"
        f"r = ese.analyze({str(render_folder / 'renders')!r}, {str(render_folder / 'reference.exr')!r}, workers=1)\n"
        "assert 'pandas' not in sys.modules, 'pandas imported by analyze'\n"
        "t = r.ese\n"
        "assert type(t).__name__ == 'DataFrame' and r.ese is t\n"
        "print(len(t), float(t['power'].sum()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    direct = ese.analyze(render_folder / "renders", render_folder / "reference.exr", workers=1)
    from ese_toolkit.ensemble import ensemble_bands

    want = ensemble_bands(direct.mse, direct.radial, direct.frequencies, borders=direct.options["borders"])
    assert int(out[0]) == len(want) and float(out[1]) == pytest.approx(float(want["power"].sum()), rel=1e-12)
    assert direct.ese.equals(want)
