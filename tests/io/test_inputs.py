"""Inputs are what they seem, or refused (issue 21, section 3).

The reference among the renders, mixed sets, 8-bit/sRGB files, a reference of
the wrong size, and a render whose only RGB layer is prefixed, for ``analyze``
and ``check`` (library and CLI).
"""

import shutil
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit.analysis import analyze
from ese_toolkit.analysis.layout import LayoutWarning, mixed_inputs
from ese_toolkit.cli.app import app
from ese_toolkit.errors import InputError
from ese_toolkit.gates import check
from ese_toolkit.io import write_exr

OpenImageIO = pytest.importorskip("OpenImageIO")
runner = CliRunner()
LUM = np.array([0.212671, 0.715160, 0.072169])


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def scene(tmp_path):
    """A linear reference in [0.05, 0.6] and 12 noisy EXR renders (sigma 0.05, clipped to [0, 1]), 16 x 24."""
    rng = np.random.default_rng(21)
    ref = rng.uniform(0.05, 0.6, (16, 24, 3)).astype(np.float32)
    renders = [np.clip(ref + rng.normal(0, 0.05, ref.shape), 0, 1).astype(np.float32) for _ in range(12)]
    (tmp_path / "clean").mkdir()
    write_exr(tmp_path / "ref.exr", ref)
    for i, x in enumerate(renders):
        write_exr(tmp_path / "clean" / f"r{i:02d}.exr", x)
    return tmp_path, ref, renders


def _with_reference_inside(tmp_path):
    """``dirty/``: the clean renders, the reference copied in as ``reference.exr`` and as ``zz_ref.exr``."""
    dirty = tmp_path / "dirty"
    shutil.copytree(tmp_path / "clean", dirty)
    shutil.copy(tmp_path / "ref.exr", dirty / "reference.exr")
    shutil.copy(tmp_path / "ref.exr", dirty / "zz_ref.exr")
    return dirty


# -- 1. the reference among the renders -------------------------------------------------------------


def test_reference_inside_the_folder_is_skipped_and_named(scene):
    tmp_path, ref, renders = scene
    dirty = _with_reference_inside(tmp_path)
    clean = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1)
    with pytest.warns(UserWarning, match="is the reference"):
        got = analyze(dirty, dirty / "zz_ref.exr", workers=1)
    assert got.n == clean.n == 12
    assert got.expected_mse.value == clean.expected_mse.value  # the same renders, the same numbers
    np.testing.assert_array_equal(got.mse, clean.mse)
    assert dict(got.skipped) == {"reference.exr": "is the reference (same pixels)", "zz_ref.exr": "is the reference (same path)"}
    # the numbers are those of the renders: an independent numpy E[MSE] on luminance
    y_ref = ref.astype(np.float64) @ LUM
    direct = np.mean([np.mean((x.astype(np.float64) @ LUM - y_ref) ** 2) for x in renders])
    np.testing.assert_allclose(got.expected_mse.value, direct, rtol=1e-6)
    # before the fix the reference was a 13th render: E[MSE] fell by 1/13 (and 2/14 with two copies)
    assert abs(got.expected_mse.value - direct * 12 / 14) > 0.1 * direct


def test_reference_inside_is_skipped_by_check(scene):
    tmp_path, _, _ = scene
    dirty = _with_reference_inside(tmp_path)
    clean = check(tmp_path / "clean", tmp_path / "ref.exr")
    got = check(dirty, dirty / "zz_ref.exr")
    assert got.n == clean.n == 12
    assert got.statistic == clean.statistic and got.verdict == clean.verdict
    assert "skipped reference.exr: is the reference (same pixels)" in got.messages
    assert "skipped zz_ref.exr: is the reference (same path)" in got.messages


def test_reference_inside_cli(scene):
    tmp_path, _, _ = scene
    dirty = _with_reference_inside(tmp_path)
    r = _run("analyze", dirty, "--reference", dirty / "zz_ref.exr", "--out", tmp_path / "out", "--workers", 1, "--no-plots", "-q")
    assert r.exit_code == 0, r.output
    assert "zz_ref.exr: is the reference (same path)" in r.output and "reference.exr: is the reference (same pixels)" in r.output
    r = _run("check", dirty, "--reference", dirty / "zz_ref.exr", "--out", tmp_path / "chk")
    assert r.exit_code in (0, 3), r.output  # the verdict of the 12 renders, never the reference's
    assert "is the reference" in r.output


# -- 2. the reference's digest ---------------------------------------------------------------------


def test_reference_digest_names_the_reference(scene):
    tmp_path, ref, _ = scene
    a = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    shutil.copy(tmp_path / "ref.exr", tmp_path / "copy.exr")
    b = analyze(tmp_path / "clean", tmp_path / "copy.exr", workers=1, examples=False)
    write_exr(tmp_path / "other.exr", ref * 1.01)
    c = analyze(tmp_path / "clean", tmp_path / "other.exr", workers=1, examples=False)
    none = analyze(tmp_path / "clean", workers=1, examples=False)
    assert a.options["reference_digest"] == b.options["reference_digest"]  # by content, not by path
    assert isinstance(a.options["reference_digest"], str) and len(a.options["reference_digest"]) == 32
    assert c.options["reference_digest"] != a.options["reference_digest"]
    assert none.options["reference_digest"] is None  # the renders' mean is no fixed reference
    assert a.summary()["provenance"]["reference_digest"] == a.options["reference_digest"]


# -- 3. mixed sets --------------------------------------------------------------------------------


def test_mixed_inputs_unit():
    mixed, note = mixed_inputs(["a.exr", "b.exr", "c.exr"], [4, 4, 4096], [0.1, 0.2, 0.3])
    assert mixed == {"spp": {"4": 2, "4096": 1}} and "spp 4: 2, 4096: 1" in note
    mixed, note = mixed_inputs(["a.exr", "b.png"], [np.nan, np.nan], [1.0, np.nan])
    assert mixed == {"formats": {".exr": 1, ".png": 1}, "times_known": 1}
    assert "render times known for 1 of 2" in note
    assert mixed_inputs(["a.exr", "b.exr"], [np.nan, np.nan], [np.nan, np.nan]) == (None, None)


def test_mixed_spp_warns_once_and_is_recorded(tmp_path):
    rng = np.random.default_rng(3)
    ref = np.full((8, 8, 3), 0.5)
    write_exr(tmp_path / "ref.exr", ref)
    d = tmp_path / "r"
    d.mkdir()
    for i in range(6):
        write_exr(d / f"x{i}_sampleBudget_4_timeBudget_1.0.exr", ref + rng.normal(0, 0.1, ref.shape))
    write_exr(d / "x9_sampleBudget_4096_timeBudget_900.0.exr", ref + rng.normal(0, 0.003, ref.shape))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = analyze(d, tmp_path / "ref.exr", workers=1, examples=False)
    notes = [str(w.message) for w in caught if issubclass(w.category, LayoutWarning) and "mixed" in str(w.message)]
    assert len(notes) == 1 and "spp 4: 6, 4096: 1" in notes[0]
    assert a.options["mixed"] == {"spp": {"4": 6, "4096": 1}}
    plain = analyze(sorted(d.iterdir())[:6], tmp_path / "ref.exr", workers=1, examples=False)
    assert plain.options["mixed"] is None
    r = _run("analyze", d, "--reference", tmp_path / "ref.exr", "--out", tmp_path / "o", "--workers", 1, "--no-plots", "-q")
    assert r.exit_code == 0 and r.output.count("mixed inputs among the 7 renders") == 1, r.output


def test_png_among_timed_exrs_says_why_nothing_is_time_normalised(scene):
    tmp_path, ref, renders = scene
    d = tmp_path / "timed"
    d.mkdir()
    for i, x in enumerate(renders[:6]):
        write_exr(d / f"x{i}_sampleBudget_4_timeBudget_{1 + i}.0.exr", x)
    _write_srgb_png(renders[6], d / "x9.png")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = analyze(d, tmp_path / "ref.exr", workers=1, examples=False, input_transfer="srgb")
    notes = [str(w.message) for w in caught if "mixed inputs" in str(w.message)]
    assert len(notes) == 1
    assert "formats .exr: 6, .png: 1" in notes[0] and "render times known for 6 of 7" in notes[0]
    assert a.options["mixed"]["formats"] == {".exr": 6, ".png": 1} and a.options["mixed"]["times_known"] == 6
    assert a.options["time_normalized"] is False
    r = check(d, tmp_path / "ref.exr", input_transfer="srgb")
    assert sum("mixed inputs" in m for m in r.messages) == 1


# -- 4. non-linear inputs -------------------------------------------------------------------------


def _write_srgb_png(x, path):
    """Write linear ``x`` as an 8-bit sRGB PNG with OpenImageIO's colour management (independent of the toolkit)."""
    oiio = OpenImageIO
    h, w, c = x.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, "float"))
    buf.set_pixels(oiio.ROI(), np.ascontiguousarray(x, np.float32))
    enc = oiio.ImageBufAlgo.colorconvert(buf, "lin_rec709_scene", "srgb_rec709_scene")
    enc.set_write_format(oiio.UINT8)
    assert enc.write(str(path)), enc.geterror()


def _oiio_linear(path):
    """A PNG decoded to linear by OpenImageIO's own colorconvert (the independent decoder)."""
    oiio = OpenImageIO
    codes = oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT)  # code / 255
    h, w, c = codes.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, "float"))  # float, or colorconvert quantises its output to 8 bits
    buf.set_pixels(oiio.ROI(), codes)
    lin = oiio.ImageBufAlgo.colorconvert(buf, "srgb_rec709_scene", "lin_rec709_scene")
    return np.asarray(lin.get_pixels(oiio.FLOAT), dtype=np.float64)


@pytest.fixture
def png_scene(scene):
    tmp_path, ref, renders = scene
    d = tmp_path / "png"
    d.mkdir()
    for i, x in enumerate(renders):
        _write_srgb_png(x, d / f"r{i:02d}.png")
    return tmp_path, ref, renders, d


def test_srgb_png_renders_are_refused_without_a_decoding(png_scene):
    tmp_path, _, _, d = png_scene
    with pytest.raises(InputError, match=r"r00\.png is 8-bit \(uint8\), colour space srgb_rec709_scene.*--input-transfer srgb"):
        analyze(d, tmp_path / "ref.exr", workers=1)
    with pytest.raises(InputError, match="not linear radiance"):
        check(d, tmp_path / "ref.exr")
    for cmd in ("analyze", "check"):
        r = _run(cmd, d, "--reference", tmp_path / "ref.exr", "--out", tmp_path / f"o-{cmd}")
        assert r.exit_code == 2, r.output
        assert "--input-transfer srgb" in r.output and "Traceback" not in r.output
    with pytest.raises(InputError, match="input_transfer must be one of srgb, linear"):
        analyze(d, tmp_path / "ref.exr", workers=1, input_transfer="gamma")


def test_srgb_png_renders_decoded_match_the_exr_originals(png_scene):
    tmp_path, ref, renders, d = png_scene
    exr = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    png = analyze(d, tmp_path / "ref.exr", workers=1, examples=False, input_transfer="srgb")
    # the toolkit's decoding agrees with OpenImageIO's colour management (an independent decoder)
    y_ref = ref.astype(np.float64) @ LUM
    oiio_mse = [np.mean((_oiio_linear(d / f"r{i:02d}.png") @ LUM - y_ref) ** 2) for i in range(len(renders))]
    np.testing.assert_allclose(png.mse, oiio_mse, rtol=2e-4)  # OpenImageIO's curve is a LUT (within 2.5e-5)
    # within the quantisation noise of the EXR originals: |q| <= max EOTF slope x half a code
    q = 2.4 / 1.055 * (1.0 / 1.0) ** 1.4 * 0.5 / 255  # the sRGB EOTF's slope is largest at 1
    a = exr.expected_mse.value
    bound = 2 * np.sqrt(a) * q + q * q  # |E[(e + q)^2] - E[e^2]| <= 2 sqrt(E e^2) |q|max + q^2 (Cauchy-Schwarz)
    assert abs(png.expected_mse.value - a) <= bound
    # and the bound has teeth: taking the codes as linear (the old behaviour) is far outside it
    raw = analyze(d, tmp_path / "ref.exr", workers=1, examples=False, input_transfer="linear")
    assert abs(raw.expected_mse.value - a) > 10 * bound
    assert png.options["input_transfer"] == "srgb"


def test_srgb_png_renders_cli(png_scene):
    tmp_path, _, _, d = png_scene
    r = _run("analyze", d, "--reference", tmp_path / "ref.exr", "--input-transfer", "srgb", "--out", tmp_path / "o", "--workers", 1, "--no-plots", "-q")
    assert r.exit_code == 0, r.output
    r = _run("check", d, "--reference", tmp_path / "ref.exr", "--input-transfer", "srgb", "--out", tmp_path / "c")
    assert r.exit_code in (0, 1, 3) and "not linear" not in r.output, r.output


def test_srgb_png_reference_is_refused_with_its_name(scene):
    tmp_path, ref, _ = scene
    _write_srgb_png(ref, tmp_path / "ref.png")
    with pytest.raises(InputError, match=r"unusable reference .*ref\.png: not linear"):
        analyze(tmp_path / "clean", tmp_path / "ref.png", workers=1)
    a = analyze(tmp_path / "clean", tmp_path / "ref.png", workers=1, examples=False, input_transfer="srgb")
    b = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    assert abs(a.expected_mse.value - b.expected_mse.value) < 0.05 * b.expected_mse.value  # float renders untouched


# -- 5. a reference of the wrong size -------------------------------------------------------------


def test_reference_of_the_wrong_size_is_named(scene):
    tmp_path, ref, _ = scene
    write_exr(tmp_path / "small.exr", ref[:8, :12])
    want = r"reference .*small\.exr is 12x8 but the renders are 24x16"
    with pytest.raises(InputError, match=want):
        analyze(tmp_path / "clean", tmp_path / "small.exr", workers=1)
    with pytest.raises(InputError, match=want):
        check(tmp_path / "clean", tmp_path / "small.exr")
    r = _run("analyze", tmp_path / "clean", "--reference", tmp_path / "small.exr", "--out", tmp_path / "o")
    assert r.exit_code == 2 and "small.exr is 12x8 but the renders are 24x16" in r.output and "got 0 of" not in r.output


def test_one_odd_render_still_blames_itself(scene):
    """A single render of another size is skipped with its reason; the reference is not blamed."""
    tmp_path, ref, renders = scene
    write_exr(tmp_path / "clean" / "r00.exr", renders[0][:8])
    with pytest.warns(UserWarning, match="r00.exr: wrong size"):
        a = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    assert a.n == 11 and dict(a.skipped)["r00.exr"].startswith("wrong size: 24x8")


# -- 6. the only RGB(A) layer among others ---------------------------------------------------------


def _write_beauty_depth(path, rgb, z):
    """Channels beauty.R/G/B/A and depth.Z, written by OpenEXR itself."""
    import OpenEXR

    chans = {f"beauty.{c}": np.ascontiguousarray(rgb[:, :, i], np.float32) for i, c in enumerate("RGB")}
    chans["beauty.A"] = np.ones(rgb.shape[:2], np.float32)
    chans["depth.Z"] = np.ascontiguousarray(z, np.float32)
    with OpenEXR.File({"compression": OpenEXR.PIZ_COMPRESSION, "type": OpenEXR.scanlineimage}, chans) as f:
        f.write(str(path))


@pytest.mark.parametrize("first_plain", [True, False])
def test_beauty_depth_renders_are_read_from_beauty(scene, first_plain):
    tmp_path, ref, renders = scene
    d = tmp_path / "bd"
    d.mkdir()
    rng = np.random.default_rng(5)
    for i, x in enumerate(renders):
        if first_plain and i == 0:
            write_exr(d / f"r{i:02d}.exr", x)  # the layout is resolved on an unprefixed file
        else:
            _write_beauty_depth(d / f"r{i:02d}.exr", x, rng.uniform(1, 100, x.shape[:2]))
    clean = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    got = analyze(d, tmp_path / "ref.exr", workers=1, examples=False)
    assert got.n == 12 and got.skipped == []
    np.testing.assert_array_equal(got.mse, clean.mse)  # the beauty layer, bit for bit; depth never enters
    r = check(d, tmp_path / "ref.exr")
    assert r.n == 12 and not any("skipped" in m for m in r.messages)


def test_beauty_depth_reference(scene):
    tmp_path, ref, _ = scene
    _write_beauty_depth(tmp_path / "bdref.exr", ref, np.full(ref.shape[:2], 7.0))
    a = analyze(tmp_path / "clean", tmp_path / "bdref.exr", workers=1, examples=False)
    b = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    np.testing.assert_array_equal(a.mse, b.mse)
    assert a.options["reference_layer"] == "beauty"


def test_input_transfer_reaches_compare_and_convergence(scene):
    tmp_path, ref, _ = scene
    rng = np.random.default_rng(8)
    for name, sigma in (("s1", 0.08), ("s4", 0.04)):
        (tmp_path / name).mkdir()
        for i in range(8):
            _write_srgb_png(np.clip(ref + rng.normal(0, sigma, ref.shape), 0, 1), tmp_path / name / f"r{i}.png")
    a, b, ref_path = tmp_path / "s1", tmp_path / "s4", tmp_path / "ref.exr"
    conv = ("convergence", a, b, "--reference", ref_path, "--budgets", "1,4", "--no-self", "--no-plots", "--workers", 1, "-q")
    cmp = ("compare", a, b, "--reference", ref_path, "--workers", 1, "-q")
    for args in (conv + ("--out", tmp_path / "c0"), cmp):
        r = _run(*args)
        assert r.exit_code == 2 and "--input-transfer srgb" in r.output, r.output
    r = _run(*conv, "--out", tmp_path / "c1", "--input-transfer", "srgb")
    assert r.exit_code == 0, r.output
    r = _run(*cmp, "--input-transfer", "srgb")
    assert r.exit_code in (0, 1, 3) and "not linear" not in r.output, r.output


def test_a_flat_folders_reference_file_is_the_reference(scene):
    """``ese analyze folder`` with ``reference.exr`` among the renders: it is found as the reference, not analysed as a render."""
    tmp_path, _, _ = scene
    d = tmp_path / "flat"
    shutil.copytree(tmp_path / "clean", d)
    shutil.copy(tmp_path / "ref.exr", d / "reference.exr")
    clean = analyze(tmp_path / "clean", tmp_path / "ref.exr", workers=1, examples=False)
    with pytest.warns(UserWarning, match="reference.exr: is the reference"):
        got = analyze(d, workers=1, examples=False)
    assert got.options["reference"].endswith("reference.exr") and got.n == 12
    assert got.expected_mse.value == clean.expected_mse.value
    r = _run("check", d, "--out", tmp_path / "chk")
    assert "skipped reference.exr: is the reference (same path)" in r.output and r.exit_code in (0, 3), r.output


def test_the_cache_keys_on_the_transfer(png_scene, tmp_path):
    """A rerun into the same cache with another decoding recomputes (the transfer is part of every chunk's key)."""
    base, ref, _, d = png_scene
    kw = {"workers": 1, "examples": False, "cache_dir": tmp_path / "cache"}
    a = analyze(d, base / "ref.exr", input_transfer="srgb", **kw)
    b = analyze(d, base / "ref.exr", input_transfer="linear", **kw)
    assert b.options["cache"]["reused"] == 0 and b.expected_mse.value > 10 * a.expected_mse.value
