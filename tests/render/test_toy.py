"""The toy integrator: exact reference, unbiasedness, variance, spectra, 1/spp rate, determinism, folders."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import integrate, stats

from ese_toolkit.errors import InputError
from ese_toolkit.render import toy
from ese_toolkit.render.toy import ALGORITHMS, SCENE, reference, render, render_folder, run_seed

LUM = np.array([0.212671, 0.715160, 0.072169])


def _runs(algorithm, n, *, size, spp, seed0=0):
    return np.stack([render(algorithm, width=size, height=size, spp=spp, seed=seed0 + s) for s in range(n)])


def _spatial(x, y, c):
    """The scene's integrand integrated over u1, u2 (written out independently of the module)."""
    sc = SCENE
    lamp = np.exp(-((x - sc["lamp_x"]) ** 2 + (y - sc["lamp_y"]) ** 2) / (2 * sc["lamp_sigma"] ** 2))
    spot = np.exp(
        -((x - sc["spot_x"]) ** 2) / (2 * sc["spot_sigma_x"] ** 2)
        - (y - sc["spot_y"]) ** 2 / (2 * sc["spot_sigma_y"] ** 2)
    )
    diffuse = sc["ambient"][c] + sc["gradient"][c] * (1 - y) + sc["lamp"][c] * lamp
    return diffuse + sc["caustic"][c] * (sc["wash"] + spot)


def test_registry_and_output_shape():
    assert list(ALGORITHMS) == ["pt", "is", "mcmc", "pt-clamp"]
    assert all(isinstance(d, str) and d for d in ALGORITHMS.values())
    for name in ALGORITHMS:
        img = render(name, width=7, height=5, spp=2, seed=3)
        assert img.shape == (5, 7, 3) and img.dtype == np.float64
        assert np.isfinite(img).all() and (img >= 0).all()


def test_reference_matches_numerical_quadrature():
    w, h = 12, 8
    ref = reference(w, h)
    # Gauss-Legendre, 24 nodes per pixel and axis, on the independently written integrand.
    t, wt = np.polynomial.legendre.leggauss(24)
    t, wt = (t + 1) / 2, wt / 2
    for j in range(h):
        for i in range(w):
            x = (i + t) / w
            y = (j + t) / h
            X, Y = np.meshgrid(x, y)
            for c in range(3):
                v = wt @ _spatial(X, Y, c) @ wt
                assert ref[j, i, c] == pytest.approx(v, rel=1e-10)


def test_lobe_integrates_to_one():
    c, s = SCENE["lobe_center"], SCENE["lobe_width"]
    z = math.atan((1 - c) / s) + math.atan(c / s)
    mass, _ = integrate.quad(lambda u: (s / z) / ((u - c) ** 2 + s**2), 0, 1, points=[c], limit=200)
    assert mass == pytest.approx(1.0, rel=1e-10)


def test_reference_is_the_mean_of_many_renders_at_large_budget():
    # The image mean over a huge budget converges to the reference mean (a global check).
    img = render("is", width=16, height=16, spp=4096, seed=11)
    ref = reference(16, 16)
    assert np.abs(img - ref).max() < 0.02 * ref.max()
    assert float(img.mean()) == pytest.approx(float(ref.mean()), rel=1e-3)


def _fail_share(runs, ref, alpha=0.01):
    n = len(runs)
    mean = runs.mean(axis=0)
    se = runs.std(axis=0, ddof=1) / math.sqrt(n)
    t = (mean - ref) / se
    p = 2 * stats.t.sf(np.abs(t), n - 1)
    sidak = 1 - (1 - alpha) ** (1 / p.size)
    return float((p < sidak).mean())


@pytest.fixture(scope="module")
def small_runs():
    """1000 runs of 16 spp on 16 x 16 pixels per algorithm (about 1 s)."""
    return {a: _runs(a, 1000, size=16, spp=16) for a in ("pt", "is", "pt-clamp")}


def test_pt_and_is_are_unbiased_and_pt_clamp_is_not(small_runs):
    ref = reference(16, 16)
    assert _fail_share(small_runs["pt"], ref) <= 0.005
    assert _fail_share(small_runs["is"], ref) <= 0.005
    assert _fail_share(small_runs["pt-clamp"], ref) >= 0.2
    # Same seeds give common random numbers: clamping only ever removes energy.
    assert (small_runs["pt-clamp"] <= small_runs["pt"]).all()
    assert float((small_runs["pt-clamp"].mean(axis=0) @ LUM - ref @ LUM).mean()) < 0


def test_importance_sampling_has_lower_variance(small_runs):
    v_pt = small_runs["pt"].var(axis=0, ddof=1)
    v_is = small_runs["is"].var(axis=0, ddof=1)
    assert (v_is < v_pt).mean() >= 0.99
    assert float((v_is / v_pt).mean()) < 0.5


def _band_ratio(algorithm, *, size=64, runs=16):
    ref_y = reference(size, size) @ LUM
    f = np.fft.fftfreq(size)
    rho = np.hypot(f[None, :], f[:, None])
    power = np.zeros((size, size))
    for s in range(runs):
        e = render(algorithm, width=size, height=size, spp=1, seed=100 + s) @ LUM - ref_y
        power += np.abs(np.fft.fft2(e)) ** 2 / (size * size)
    power /= runs
    return power[rho <= 0.05].mean() / power[rho >= 0.25].mean()


def test_error_spectra_pt_flat_mcmc_low_frequency():
    r_pt = _band_ratio("pt")
    r_mcmc = _band_ratio("mcmc")
    assert 0.5 <= r_pt <= 2.0
    assert r_mcmc >= 3 * r_pt


@pytest.mark.parametrize("algorithm", ["pt", "is"])
def test_expected_mse_scales_as_one_over_spp(algorithm):
    ref_y = reference(32, 32) @ LUM
    z = stats.norm.ppf(0.975)
    intervals = []
    for spp in (1, 2, 4, 8):
        mse = np.array(
            [
                np.mean((render(algorithm, width=32, height=32, spp=spp, seed=10_000 * spp + s) @ LUM - ref_y) ** 2)
                for s in range(400)
            ]
        )
        m, se = mse.mean() * spp, mse.std(ddof=1) / math.sqrt(mse.size) * spp
        intervals.append((m - z * se, m + z * se))
    lows, highs = zip(*intervals)
    assert max(lows) <= min(highs), intervals  # all four intervals share a point


def test_mcmc_image_integral_is_b_for_any_budget():
    # Expected-value splatting conserves the normalisation: the mean luminance of an
    # mcmc image equals b, the bootstrap estimate, whatever spp (total mutations W*H*spp).
    means = [float((render("mcmc", width=24, height=20, spp=spp, seed=5) @ LUM).mean()) for spp in (1, 3, 8)]
    assert means[1] == pytest.approx(means[0], rel=1e-9)
    assert means[2] == pytest.approx(means[0], rel=1e-9)
    # and b estimates the reference's mean luminance
    ref_mean = float((reference(24, 20) @ LUM).mean())
    bs = [float((render("mcmc", width=24, height=20, spp=1, seed=s) @ LUM).mean()) for s in range(200)]
    assert np.mean(bs) == pytest.approx(ref_mean, abs=4 * np.std(bs, ddof=1) / math.sqrt(200))


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_deterministic_per_seed(algorithm):
    a = render(algorithm, width=20, height=10, spp=2, seed=42)
    b = render(algorithm, width=20, height=10, spp=2, seed=42)
    c = render(algorithm, width=20, height=10, spp=2, seed=43)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.mean(a != c) > 0.5


def test_bad_arguments_raise_input_errors():
    with pytest.raises(InputError, match="algorithm must be one of"):
        render("bdpt", width=4, height=4, spp=1, seed=0)
    with pytest.raises(ValueError, match="width must be"):
        render("pt", width=0, height=4, spp=1, seed=0)
    with pytest.raises(ValueError, match="spp must be an integer"):
        render("pt", width=4, height=4, spp=1.5, seed=0)
    with pytest.raises(ValueError, match="seed must be"):
        render("pt", width=4, height=4, spp=1, seed=-1)
    with pytest.raises(ValueError, match="seed must be"):
        render("pt", width=4, height=4, spp=1, seed=2**64)


def test_run_seeds_are_distinct():
    seeds = {run_seed(s, k) for s in range(4) for k in range(256)}
    assert len(seeds) == 4 * 256


def test_render_folder_layout(tmp_path):
    from ese_toolkit.io import discover_renders, read_header, read_image, render_metadata

    out = render_folder(tmp_path / "toy", algorithm="is", runs=3, spp=2, width=10, height=6, seed=9, workers=1, progress=False)
    names = sorted(p.name for p in (out / "renders").iterdir())
    assert names == ["is_0000.exr", "is_0000.json", "is_0001.exr", "is_0001.json", "is_0002.exr", "is_0002.json"]
    ref = read_image(out / "reference.exr").pixels
    np.testing.assert_allclose(ref, reference(10, 6).astype(np.float32))
    img = read_image(out / "renders" / "is_0001.exr").pixels
    np.testing.assert_array_equal(img, render("is", width=10, height=6, spp=2, seed=run_seed(9, 1)).astype(np.float32))
    side = json.loads((out / "renders" / "is_0001.json").read_text())
    assert side["spp"] == 2 and side["time_s"] > 0
    header = read_header(out / "renders" / "is_0001.exr")
    assert header["ese_spp"] == 2 and header["ese_time_s"] == pytest.approx(side["time_s"], rel=1e-6)
    meta = render_metadata(out / "renders" / "is_0001.exr", header)
    assert meta.spp == 2 and meta.time_s == pytest.approx(side["time_s"])
    found = discover_renders(out)
    assert [p.name for p in found.paths] == ["is_0000.exr", "is_0001.exr", "is_0002.exr"]
    assert found.reference == out / "reference.exr"


def test_render_folder_in_processes_matches_serial(tmp_path):
    from ese_toolkit.io import read_image

    a = render_folder(tmp_path / "a", algorithm="mcmc", runs=3, spp=1, width=8, height=8, workers=2, progress=False)
    b = render_folder(tmp_path / "b", algorithm="mcmc", runs=3, spp=1, width=8, height=8, workers=1, progress=False)
    for k in range(3):
        name = f"renders/mcmc_{k:04d}.exr"
        np.testing.assert_array_equal(read_image(a / name).pixels, read_image(b / name).pixels)


def test_render_folder_refuses_to_clobber(tmp_path):
    out = tmp_path / "toy"
    render_folder(out, algorithm="pt", runs=2, spp=1, width=4, height=4, workers=1, progress=False)
    with pytest.raises(InputError, match="not empty"):
        render_folder(out, algorithm="pt", runs=2, spp=1, width=4, height=4, workers=1, progress=False)
    # overwrite replaces the earlier toy renders, stale ones included
    render_folder(out, algorithm="is", runs=1, spp=1, width=4, height=4, workers=1, progress=False, overwrite=True)
    assert sorted(p.name for p in (out / "renders").iterdir()) == ["is_0000.exr", "is_0000.json"]
    # files the toy renderer did not write are never removed
    (out / "renders" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="did not write"):
        render_folder(out, algorithm="pt", runs=1, spp=1, width=4, height=4, workers=1, progress=False, overwrite=True)
    assert (out / "renders" / "notes.txt").read_text() == "mine"
    assert (out / "renders" / "is_0000.exr").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is a file"):
        render_folder(tmp_path / "file", algorithm="pt", runs=1, spp=1, width=4, height=4, workers=1, progress=False)


def test_render_folder_validates_before_writing(tmp_path):
    with pytest.raises(InputError):
        render_folder(tmp_path / "x", algorithm="nope", runs=1, spp=1, width=4, height=4, progress=False)
    with pytest.raises(ValueError, match="runs"):
        render_folder(tmp_path / "x", algorithm="pt", runs=0, spp=1, width=4, height=4, progress=False)
    assert not (tmp_path / "x").exists()


def test_c_kernel_checks_its_buffers():
    kernels = toy._kernels()
    params = toy._PARAMS
    with pytest.raises(ValueError, match="out must hold"):
        kernels.render(np.empty((4, 4, 2)), 0, 4, 4, 1, 0, params)
    with pytest.raises(ValueError, match="params must hold"):
        kernels.render(np.empty((4, 4, 3)), 0, 4, 4, 1, 0, params[:-1].copy())
    with pytest.raises(ValueError, match="algorithm id"):
        kernels.render(np.empty((4, 4, 3)), 9, 4, 4, 1, 0, params)
    with pytest.raises(TypeError):
        kernels.render(np.empty((4, 4, 3))[::2], 0, 4, 4, 1, 0, params)  # not contiguous
