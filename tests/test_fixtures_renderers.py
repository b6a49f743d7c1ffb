"""Claims about real Blender Cycles 5.0.1 and LuxCore 2.11.2 renders, on the committed files only.

``fixtures/make_cycles.py`` (bpy) and ``fixtures/make_luxcore.py`` (pyluxcore)
regenerate ``fixtures/cycles/`` and ``fixtures/luxcore/``; neither runs here.
The scene is the same small room in both (glass ball, glossy metal cube, area
light), 32 x 32, 4096-spp references; ``fixtures/README.md`` says how each set
was made. Expected numbers are computed here with plain numpy from the files,
independently of the toolkit's analysis code.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit import analyze
from ese_toolkit.cli.app import app
from ese_toolkit.gates import check
from ese_toolkit.io import read_header, read_image

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
LUX = FIXTURES / "luxcore"
CYC = FIXTURES / "cycles"
LUMA = np.array([0.212671, 0.715160, 0.072169])
Z99 = 2.5758293035489004

SETS = {  # folder: (renders, spp per render, sampler)
    LUX / "spp4": (40, 4, "RANDOM"),
    LUX / "spp16": (40, 16, "RANDOM"),
    LUX / "clamped": (24, 4, "RANDOM"),
    LUX / "tilepath_identical": (8, 4, "TILEPATHSAMPLER"),
    CYC / "spp4": (24, 4, "TABULATED_SOBOL"),
    CYC / "spp4_multilayer": (24, 4, "TABULATED_SOBOL"),
    CYC / "spp4_half_dwaa": (24, 4, "TABULATED_SOBOL"),
    CYC / "spp16": (24, 16, "TABULATED_SOBOL"),
    CYC / "clamped": (24, 4, "TABULATED_SOBOL"),
    CYC / "centre_spp4": (24, 4, "TABULATED_SOBOL"),
}


def _id(folder: Path) -> str:
    return f"{folder.parent.name}/{folder.name}"


def _renders(folder: Path) -> list[Path]:
    return sorted((folder / "renders").glob("*.exr"))


def _y(path: Path) -> np.ndarray:
    return read_image(path).pixels[:, :, :3].astype(np.float64) @ LUMA


def _stack(folder: Path) -> np.ndarray:
    return np.array([_y(p) for p in _renders(folder)])


def _mse(folder: Path) -> np.ndarray:
    ref = _y(folder / "reference.exr")
    return np.array([np.mean((_y(p) - ref) ** 2) for p in _renders(folder)])


def _spp(folder: Path) -> np.ndarray:
    return np.array([json.loads(p.with_suffix(".json").read_text())["spp"] for p in _renders(folder)], dtype=float)


def _ratio_interval(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """mean(a)/mean(b) with a 99% delta-method interval on the log ratio."""
    ma, mb = a.mean(), b.mean()
    se = math.sqrt(a.var(ddof=1) / (len(a) * ma**2) + b.var(ddof=1) / (len(b) * mb**2))
    r = ma / mb
    return r, r * math.exp(-Z99 * se), r * math.exp(Z99 * se)


def _needs(*folders: Path) -> None:
    missing = [str(f) for f in folders if not f.exists()]
    if missing:
        pytest.skip(f"fixtures missing: {missing}; run fixtures/make_cycles.py / make_luxcore.py")


def _analyze(folder: Path, **kw):
    return analyze(folder / "renders", folder / "reference.exr", examples=False, warn=False, time_normalize=False, **kw)


# --------------------------------------------------------------------------- layout and reading


@pytest.mark.parametrize("folder", list(SETS), ids=_id)
def test_sets_have_the_render_layout_and_sidecars(folder):
    _needs(folder)
    n, spp, _ = SETS[folder]
    paths = _renders(folder)
    assert len(paths) == n
    assert (folder / "reference.exr").is_file()
    for p in paths:
        car = json.loads(p.with_suffix(".json").read_text())
        assert car["time_s"] > 0
        if folder.name == "tilepath_identical":
            assert car["spp"] in (3.0, 4.0)  # TILEPATHCPU's sample statistic can lag the film
        else:  # Cycles renders exactly N; LuxCore re-renders a seed that overshoots by > 1%
            assert spp <= car["spp"] <= spp * (1.01 if folder.parent == LUX else 1.0)
        assert read_image(p).pixels.shape[:2] == (32, 32)
    seeds = [json.loads(p.with_suffix(".json").read_text())["seed"] for p in paths]
    assert len(set(seeds)) == n  # a distinct seed per render, even where the engine ignores it


@pytest.mark.parametrize("folder", [LUX / "spp4", LUX / "spp16", LUX / "clamped"], ids=_id)
def test_luxcore_writes_float_rgb_zip_and_only_a_capture_date(folder):
    _needs(folder)
    for p in _renders(folder)[:3]:
        im = read_image(p)
        assert im.channels == ("R", "G", "B") and im.layer == ""
        assert im.pixels.dtype == np.float32
        head = read_header(p)
        assert "ZIP" in str(head["compression"])
        assert re.fullmatch(r"\d{4}:\d\d:\d\d \d\d:\d\d:\d\d", head["capDate"])
        # LuxCore writes no renderer, spp or time attribute: the sidecar is the only source
        standard = {"compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type", "channels", "name"}
        assert set(head) - standard == {"capDate"}


@pytest.mark.parametrize(("folder", "samples"), [(CYC / "spp4", "5"), (CYC / "spp16", "17"), (CYC / "centre_spp4", "4")], ids=["spp4", "spp16", "centre_spp4"])
def test_cycles_writes_blender_attributes(folder, samples):
    """Blender's stamp: ``RenderTime`` as ``MM:SS.cc`` and ``cycles.<layer>.samples`` as a string.

    The skip-centre sets render samples 1..N of N + 1 (sample subset), and Blender writes the
    total, N + 1: the sidecar's spp is the true count there.
    """
    _needs(folder)
    for p in _renders(folder)[:3]:
        head = read_header(p)
        assert head["Software"] == "Blender 5.0.1"
        assert re.fullmatch(r"\d\d:\d\d\.\d\d", head["RenderTime"])
        assert head["cycles.ViewLayer.samples"] == samples
        for key in ("cycles.ViewLayer.render_time", "cycles.ViewLayer.total_time", "cycles.ViewLayer.synchronization_time"):
            assert re.fullmatch(r"\d\d:\d\d\.\d\d", head[key])
        im = read_image(p)
        assert im.pixels.dtype == np.float32 and im.channels == ("R", "G", "B")


def test_cycles_multilayer_is_multipart_and_reads_the_combined_pass():
    import OpenEXR

    _needs(CYC / "spp4_multilayer", CYC / "spp4")
    multi, single = _renders(CYC / "spp4_multilayer"), _renders(CYC / "spp4")
    with OpenEXR.File(str(multi[0])) as f:
        parts = [p.name() for p in f.parts]
    assert parts == ["ViewLayer.Combined", "ViewLayer.Depth"]  # multipart, one part per pass
    for m, s in zip(multi, single, strict=True):
        a, b = read_image(m), read_image(s)
        assert "ViewLayer.Combined" in a.layer
        np.testing.assert_array_equal(a.pixels, b.pixels)  # the same render, saved twice


def test_cycles_half_dwaa_copy_is_lossy_but_close():
    _needs(CYC / "spp4_half_dwaa", CYC / "spp4")
    half, full = _renders(CYC / "spp4_half_dwaa"), _renders(CYC / "spp4")
    assert "DWAA" in str(read_header(half[0])["compression"])
    diffs = []
    for h, f in zip(half, full, strict=True):
        a, b = _y(h), _y(f)
        diffs.append(np.abs(a - b) / np.maximum(np.abs(b), 1e-3))
    d = np.concatenate([x.ravel() for x in diffs])
    assert d.max() > 1e-4  # lossy: not the float data
    assert np.median(d) < 5e-3


# --------------------------------------------------------------------------- E[MSE]


@pytest.mark.parametrize("folder", [f for f in SETS if f.name != "tilepath_identical"], ids=_id)
def test_expected_mse_equals_numpy(folder):
    _needs(folder)
    mse = _mse(folder)
    a = _analyze(folder)
    assert a.n == len(mse)
    np.testing.assert_allclose(a.mse, mse, rtol=1e-6)
    assert a.expected_mse.value == pytest.approx(mse.mean(), rel=1e-6)
    assert a.expected_mse.low < mse.mean() < a.expected_mse.high


def test_luxcore_random_sampler_emse_scales_with_spp():
    """LuxCore's RANDOM sampler is not stratified across spp: E[MSE] ~ 1/spp.

    The spp ratio is the real one from the sidecars (PATHCPU overshoots ``haltspp``
    slightly). 32 x 32 x 40 renders of a scene with caustics through glass are
    heavy-tailed, so the point ratio is checked against the spp ratio with its
    own 99% interval, and the interval must exclude the ratios of the wrong laws
    (RMSE instead of MSE: 2; 1/spp^2: 16) and of a stratified sampler (>= 5.5
    here: LuxCore SOBOL measured 5.56 at 64 x 64; the issue found 6.6).
    """
    _needs(LUX / "spp4", LUX / "spp16")
    m4, m16 = _mse(LUX / "spp4"), _mse(LUX / "spp16")
    spp_ratio = _spp(LUX / "spp16").mean() / _spp(LUX / "spp4").mean()
    r, lo, hi = _ratio_interval(m4, m16)
    assert lo < spp_ratio < hi
    assert 2.0 < lo and hi < 5.5
    # measured on these files: 4.17 for 4.00x the spp, 99% interval [3.55, 4.89]; the issue's
    # "within 10%" holds here, though a regeneration need not (the interval is +-17%)
    assert abs(r / spp_ratio - 1) < 0.10
    a4, a16 = _analyze(LUX / "spp4"), _analyze(LUX / "spp16")
    assert a4.expected_mse.value / a16.expected_mse.value == pytest.approx(r, rel=1e-6)


def test_cycles_sobol_converges_faster_than_one_over_spp():
    """Cycles' Tabulated Sobol is stratified across samples: 4x the spp cuts E[MSE] by more than 4x."""
    _needs(CYC / "spp4", CYC / "spp16")
    r, lo, hi = _ratio_interval(_mse(CYC / "spp4"), _mse(CYC / "spp16"))
    assert lo > 4.0 * 1.1, (r, lo, hi)


def test_multilayer_and_half_copies_give_the_same_emse():
    _needs(CYC / "spp4", CYC / "spp4_multilayer", CYC / "spp4_half_dwaa")
    full = _analyze(CYC / "spp4")
    multi = _analyze(CYC / "spp4_multilayer")
    half = _analyze(CYC / "spp4_half_dwaa")
    assert multi.expected_mse.value == full.expected_mse.value
    np.testing.assert_array_equal(multi.mse, full.mse)
    assert half.expected_mse.value == pytest.approx(full.expected_mse.value, rel=0.01)
    assert half.expected_mse.value != full.expected_mse.value


# --------------------------------------------------------------------------- bias


def _partial_pixels(ref: np.ndarray) -> np.ndarray:
    """Pixels the emitter covers only partly (between 10% and 90% of its radiance)."""
    return (ref > 0.1 * ref.max()) & (ref < 0.9 * ref.max())


@pytest.mark.parametrize(("folder", "biased"), [(CYC / "spp4", False), (CYC / "centre_spp4", True)], ids=["skip_centre", "centre"])
def test_cycles_first_sample_at_the_pixel_centre_biases_edges(folder, biased):
    """Cycles puts sample 0 at the pixel centre; at 4 spp that biases partly covered pixels by
    (f(centre) - mean) / 4. Skipping sample 0 (sample subset offset 1) removes it. Tested with
    numpy: a t statistic over renders of the mean error on the emitter's partly covered pixels."""
    _needs(folder)
    ref = _y(folder / "reference.exr")
    mask = _partial_pixels(ref)
    d = _stack(folder)[:, mask] - ref[mask]
    # the sign of the bias depends on which side of the centre the emitter is: sum t^2
    t = d.mean(axis=0) / (d.std(axis=0, ddof=1) / math.sqrt(len(d)))
    k = int(mask.sum())
    mean_t2 = float(np.mean(t**2))  # E[t^2] = (N-1)/(N-3) ~ 1.1 per unbiased pixel
    assert k >= 8
    if biased:
        assert mean_t2 > 4.0, mean_t2
    else:
        assert mean_t2 < 2.0, mean_t2


UNBIASED = [LUX / "spp4", LUX / "spp16", CYC / "spp4", CYC / "spp16", CYC / "spp4_multilayer"]
BIASED = [LUX / "clamped", CYC / "clamped"]


@pytest.mark.parametrize(
    "folder",
    UNBIASED,
    ids=_id,
)
def test_check_passes_unbiased_sets(folder):
    _needs(folder)
    r = check(folder / "renders", folder / "reference.exr")
    assert r.verdict == "unbiased" and r.passed


@pytest.mark.parametrize("folder", BIASED, ids=_id)
def test_check_catches_the_clamps(folder):
    """LuxCore ``path.clamping.variance.maxvalue = 10`` and Cycles' default indirect clamp (10)."""
    _needs(folder)
    r = check(folder / "renders", folder / "reference.exr")
    assert r.verdict == "biased" and not r.passed


def test_check_does_not_pass_cycles_pixel_centre_sample():
    _needs(CYC / "centre_spp4")
    r = check(CYC / "centre_spp4" / "renders", CYC / "centre_spp4" / "reference.exr")
    assert not r.passed and r.verdict != "unbiased"


def test_clamps_lower_the_mean_where_numpy_says_so():
    """Independent of ``check``: a clamp removes energy, so the image mean falls (t over renders)."""
    for folder in BIASED:
        _needs(folder)
        ref = _y(folder / "reference.exr")
        means = _stack(folder).mean(axis=(1, 2))
        t = (means.mean() - ref.mean()) / (means.std(ddof=1) / math.sqrt(len(means)))
        assert t < -2.5, (folder, t)  # one-sided t-test at 1% (23 df: -2.50)


def test_cli_check_on_the_cycles_clamp_exits_1(tmp_path):
    _needs(CYC / "clamped")
    r = CliRunner().invoke(app, ["check", str(CYC / "clamped"), "--out", str(tmp_path / "out")])
    assert r.exit_code == 1, r.output
    assert r.output.upper().startswith("BIASED")


# --------------------------------------------------------------------------- independence


def test_tilepath_renders_are_pixel_identical_despite_distinct_seeds():
    """LuxCore's TILEPATHCPU ignores ``renderengine.seed``: 8 seeds, one image."""
    _needs(LUX / "tilepath_identical")
    stack = _stack(LUX / "tilepath_identical")
    assert np.all(stack == stack[0])
    assert stack[0].std() > 0  # a real image, not a blank


def test_check_refuses_identical_renders():
    # issue 21: copies of one image are never a pass; without the reference's variance they are a setup error
    from ese_toolkit.errors import InputError

    _needs(LUX / "tilepath_identical")
    folder = LUX / "tilepath_identical"
    with pytest.raises(InputError, match="all 8 renders are identical"):
        check(folder / "renders", folder / "reference.exr")
    a = _analyze(folder)
    ind = a.options["independence"]
    assert not ind["independent"] and ind["n_duplicates"] == a.n - 1
    assert not a.expected_mse.reliable  # no confident interval from copies


# --------------------------------------------------------------------------- metadata


def test_sidecars_give_spp_and_time():
    for folder in SETS:
        if folder.name == "tilepath_identical":
            continue
        _needs(folder)
        a = _analyze(folder)
        cars = [json.loads(p.with_suffix(".json").read_text()) for p in _renders(folder)]
        real = np.array([c["spp"] for c in cars], dtype=float)  # LuxCore: 4.0xx, the real count
        got = np.asarray(a.spp, dtype=float)
        assert np.all((got == np.floor(real)) | np.isclose(got, real)), folder  # int or exact
        np.testing.assert_allclose(a.time_s, [c["time_s"] for c in cars])


def _blender_seconds(text: str) -> float:
    parts = [float(x) for x in text.split(":")]
    return sum(v * 60**i for i, v in enumerate(reversed(parts)))


def test_blender_header_metadata_without_sidecars(tmp_path):
    """With the sidecars removed, spp and time come from Blender's own attributes."""
    src = CYC / "centre_spp4"
    _needs(src)
    shutil.copytree(src / "renders", tmp_path / "renders", ignore=shutil.ignore_patterns("*.json"))
    a = analyze(tmp_path / "renders", src / "reference.exr", examples=False, warn=False, time_normalize=False)
    assert np.all(a.spp == 4)
    want = [_blender_seconds(read_header(p)["RenderTime"]) for p in sorted((tmp_path / "renders").glob("*.exr"))]
    np.testing.assert_allclose(a.time_s, want)
