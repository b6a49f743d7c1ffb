"""Claims about real Mitsuba 3 renders, checked on the committed fixtures only (no rendering).

All numbers are computed here with plain numpy from the files, independently of
the toolkit's analysis code; ``fixtures/make_fixtures.py`` regenerates the files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ese_toolkit.errors import ReadError
from ese_toolkit.io import read_image

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
LUMA = np.array([0.212671, 0.715160, 0.072169])
Z95 = 1.959963984540054


def _y(path: Path) -> np.ndarray:
    return read_image(path).pixels[:, :, :3].astype(np.float64) @ LUMA


def _renders(folder: Path) -> list[Path]:
    return sorted((folder / "renders").glob("*.exr"))


def _mse(folder: Path) -> np.ndarray:
    ref = _y(folder / "reference.exr")
    return np.array([np.mean((_y(p) - ref) ** 2) for p in _renders(folder)])


def _mean_ci(x: np.ndarray) -> tuple[float, float, float]:
    m = float(np.mean(x))
    h = Z95 * float(np.std(x, ddof=1)) / np.sqrt(len(x))
    return m, m - h, m + h


def _needs(*names: str) -> None:
    missing = [n for n in names if not (FIXTURES / n).exists()]
    if missing:
        pytest.skip(f"fixtures missing: {missing}; run fixtures/make_fixtures.py")


# --------------------------------------------------------------------------- layout


@pytest.mark.parametrize(
    ("name", "n", "size", "spp"),
    [("cbox_path", 32, (48, 48), 1), ("cbox_ptracer", 32, (48, 48), 1), ("cbox_path_spp8", 32, (32, 32), 8), ("tiny", 16, (32, 32), 4)],
)
def test_fixture_folders_have_the_render_layout(name, n, size, spp):
    _needs(name)
    import json

    folder = FIXTURES / name
    paths = _renders(folder)
    assert len(paths) == n
    for p in paths:
        im = read_image(p)
        assert im.pixels.shape == (*size, 3) and im.pixels.dtype == np.float32
        side = json.loads(p.with_suffix(".json").read_text())
        assert side["spp"] == spp and side["time_s"] > 0
    assert read_image(folder / "reference.exr").pixels.shape == (*size, 3)


# --------------------------------------------------------------------------- (1) the proxy claim


def test_expected_mse_times_spp_is_constant_over_the_spp_series():
    """E[MSE] ~ Var/spp for an unbiased path tracer: E[MSE]*spp agrees across spp 1, 2, 4, 8."""
    names = [f"cbox_path_spp{k}" for k in (1, 2, 4, 8)]
    _needs(*names)
    cis = []
    for k, name in zip((1, 2, 4, 8), names):
        cis.append(_mean_ci(_mse(FIXTURES / name) * k))
    lows = [c[1] for c in cis]
    highs = [c[2] for c in cis]
    values = np.array([c[0] for c in cis])
    # One constant lies inside every interval ...
    assert max(lows) < min(highs), cis
    # ... and the pooled (inverse-variance weighted) value is inside each interval.
    w = np.array([1.0 / ((c[2] - c[1]) / (2 * Z95)) ** 2 for c in cis])
    pooled = float(np.sum(w * values) / np.sum(w))
    for c in cis:
        assert c[1] < pooled < c[2], (pooled, cis)
    # E[MSE] itself falls by ~8x from spp 1 to spp 8 (not constant), so the test has teeth.
    assert _mse(FIXTURES / names[0]).mean() / _mse(FIXTURES / names[-1]).mean() > 4


# --------------------------------------------------------------------------- (2) path vs ptracer


def _light(folder: Path) -> np.ndarray:
    return _y(folder / "reference.exr") > 5.0  # the 16 pixels that see the ceiling light


def test_path_and_ptracer_share_a_reference_and_ptracer_is_far_less_noisy_at_equal_spp():
    """Cornell box, 1 spp, max_depth 8, box filter.

    The particle tracer's E[MSE] is ~14x lower than the path tracer's. Physics:
    (a) 92% of the path tracer's squared error sits in the pixels that see the
    area light: one jittered camera ray per pixel hits or misses the bright
    emitter (radiance ~10 against ~0.5 for the ceiling), a Bernoulli error on
    the light's edge pixels. The particle tracer renders the visible emitter by
    sampling points on it and projecting them to the camera (W*H of them per
    spp), so each light pixel gets ~150 samples. (b) Elsewhere every light path
    is connected to the camera at each of its diffuse vertices, several
    contributions per path, where the path tracer has one camera path per
    pixel; so even away from the light the particle tracer's E[MSE] is ~2.4x
    lower (it takes ~1.9x the time per run, so it also wins at equal time here).
    """
    _needs("cbox_path", "cbox_ptracer")
    path, pt = FIXTURES / "cbox_path", FIXTURES / "cbox_ptracer"
    # Both converge to one image (make_fixtures checks this); ptracer uses the path reference.
    assert np.array_equal(_y(path / "reference.exr"), _y(pt / "reference.exr"))
    mp, mt = _mse(path), _mse(pt)
    _, lo_p, _ = _mean_ci(mp)
    _, _, hi_t = _mean_ci(mt)
    assert hi_t < lo_p
    assert 8 < mp.mean() / mt.mean() < 25
    # Where the error lives: the light pixels.
    light = _light(path)
    assert 8 <= light.sum() <= 32
    for folder, lo, hi in ((path, 0.8, 1.0), (pt, 0.3, 0.7)):
        ref = _y(folder / "reference.exr")
        sq = np.mean([(_y(p) - ref) ** 2 for p in _renders(folder)], axis=0)
        share = sq[light].sum() / sq.sum()
        assert lo < share < hi, (folder.name, share)


def _radial_shape(folder: Path, mask: np.ndarray | None) -> tuple[float, float]:
    """Ensemble-mean normalised power |FFT(e)|^2/(HW): (low ring / mean, high ring / mean)."""
    ref = _y(folder / "reference.exr")
    ps = []
    for p in _renders(folder):
        e = _y(p) - ref
        if mask is not None:
            e = np.where(mask, 0.0, e)
        ps.append(np.abs(np.fft.fft2(e)) ** 2 / e.size)
    pw = np.mean(ps, axis=0)
    h, w = pw.shape
    rho = np.hypot(np.fft.fftfreq(h)[:, None], np.fft.fftfreq(w)[None, :])
    return float(pw[(rho > 0) & (rho < 0.1)].mean() / pw.mean()), float(pw[rho > 0.4].mean() / pw.mean())


def test_error_spectra_are_flat_away_from_the_light_for_both_integrators():
    """With the box filter every pixel has its own samples, so both are white noise off the light.

    With the light pixels in, the particle tracer has a low-frequency deficit
    (low/high ring ~0.8): a fixed number of emitter samples is shared among the
    light's pixels, so their errors are anti-correlated (their sum is nearly
    fixed), which removes power near DC.
    """
    _needs("cbox_path", "cbox_ptracer")
    light = _light(FIXTURES / "cbox_path")
    for name in ("cbox_path", "cbox_ptracer"):
        low, high = _radial_shape(FIXTURES / name, light)
        assert 0.7 < low < 1.3 and 0.8 < high < 1.2, (name, low, high)
    low, high = _radial_shape(FIXTURES / "cbox_ptracer", None)
    assert low / high < 0.95


# --------------------------------------------------------------------------- (3) odd files


def test_half_exr_equals_float_version_to_half_precision():
    _needs("odd")
    f = read_image(FIXTURES / "cbox_path_spp1" / "renders" / "path_0000.exr").pixels
    h = read_image(FIXTURES / "odd" / "half.exr").pixels
    assert h.dtype == np.float32 and h.shape == f.shape
    np.testing.assert_array_equal(h, f.astype(np.float16).astype(np.float32))
    assert not np.array_equal(h, f)  # the file really is half precision


def test_blender_layout_defaults_to_combined():
    _needs("odd")
    f = read_image(FIXTURES / "cbox_path_spp1" / "renders" / "path_0000.exr").pixels
    im = read_image(FIXTURES / "odd" / "blender_layers.exr")
    assert im.layer == "ViewLayer.Combined" and im.channels == ("R", "G", "B")
    np.testing.assert_array_equal(im.pixels, f)
    z = read_image(FIXTURES / "odd" / "blender_layers.exr", layer="ViewLayer.Depth")
    assert z.channels == ("Z",) and np.isclose(z.pixels[0, 0, 0], 3.0)


def test_multipart_defaults_to_the_rgb_part():
    _needs("odd")
    f = read_image(FIXTURES / "cbox_path_spp1" / "renders" / "path_0000.exr").pixels
    im = read_image(FIXTURES / "odd" / "multipart.exr")
    assert im.layer == "beauty"
    np.testing.assert_array_equal(im.pixels, f)


@pytest.mark.parametrize("name", ["truncated.exr", "not_an_image.exr"])
def test_broken_files_raise_read_error_with_a_reason(name):
    _needs("odd")
    with pytest.raises(ReadError) as info:
        read_image(FIXTURES / "odd" / name)
    msg = str(info.value)
    assert name in msg or "EXR" in msg
    assert len(msg.strip()) > len(name) + 10


def test_nan_and_wrong_size_files_read_as_they_are():
    _needs("odd")
    nan = read_image(FIXTURES / "odd" / "nan.exr").pixels
    assert np.isnan(nan).sum() == 6 and np.isnan(nan[3, 5]).all() and np.isnan(nan[10, 20]).all()
    assert read_image(FIXTURES / "odd" / "wrong_size.exr").pixels.shape == (24, 32, 3)


# --------------------------------------------------------------------------- the toolkit against numpy


@pytest.mark.parametrize("name", ["cbox_path", "cbox_ptracer", "cbox_path_spp4"])
def test_analyze_on_mitsuba_renders_matches_numpy(name):
    _needs(name)
    import ese_toolkit as ese

    folder = FIXTURES / name
    r = ese.analyze(folder, time_normalize=False, workers=1, progress=False)
    want = _mse(folder)
    assert r.n == len(want)
    np.testing.assert_allclose(r.mse, want, rtol=1e-6)
    np.testing.assert_allclose(r.expected_mse.value, want.mean(), rtol=1e-6)
    np.testing.assert_allclose(r.rmse, np.sqrt(want.mean()), rtol=1e-6)
    np.testing.assert_allclose(r.rmse_sd, np.std(np.sqrt(want), ddof=1), rtol=1e-6)


def test_analyze_skips_the_odd_renders_with_reasons():
    _needs("odd")
    import warnings

    import ese_toolkit as ese

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = ese.analyze(FIXTURES / "odd" / "mixed", time_normalize=False, workers=1, progress=False)
    assert r.n == 6
    skipped = dict(r.skipped)
    assert set(skipped) == {"nan.exr", "wrong_size.exr", "truncated.exr", "not_an_image.exr"}
    assert all(reason.strip() for reason in skipped.values())
