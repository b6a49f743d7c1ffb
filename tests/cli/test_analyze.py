import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import read_image, write_exr

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _snapshot(folder):
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def test_every_output_file(render_folder, tmp_path):
    before = _snapshot(render_folder)
    out = tmp_path / "out"
    r = _run("analyze", render_folder, "--out", out, "--workers", 1)
    assert r.exit_code == 0, r.output
    for f in ("summary.json", "renders.csv", "ese.csv", "radial.npz", "mean.exr", "std.exr", "sdpp.exr", "report.html", "ese.png", "sdpp.png"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    assert s["n_renders"] == 12 and s["n_skipped"] == 0 and s["spp"] == 4
    assert s["reference"].endswith("reference.exr") and s["time_normalized"] is True
    table = pd.read_csv(out / "renders.csv")
    assert list(table.columns) == ["file", "mse", "rmse", "mse_x_mean_time", "time_s", "spp"]
    np.testing.assert_allclose(table.mse_x_mean_time, table.mse * table.time_s.mean())
    np.testing.assert_allclose(table.rmse, np.sqrt(table.mse))
    ese_df = pd.read_csv(out / "ese.csv")
    assert {"band", "lo", "hi", "frequency", "power"} <= set(ese_df.columns)
    assert list(dict.fromkeys(ese_df.band)) == ["0-10", "10-20", "20-50", "50-80", "80-90", "90-100", "mean"]
    assert read_image(out / "sdpp.exr").pixels.shape == (24, 32, 1)
    assert read_image(out / "mean.exr").pixels.shape == (24, 32, 3)
    assert "E[MSE]" in r.output and "bootstrap" in r.output
    assert _snapshot(render_folder) == before  # inputs untouched


def test_broken_files_are_skipped_and_named(render_folder, tmp_path):
    rd = render_folder / "renders"
    (rd / "z_text.exr").write_text("this is not an EXR")
    data = (rd / "r_000.exr").read_bytes()
    (rd / "z_trunc.exr").write_bytes(data[: len(data) // 2])
    write_exr(rd / "z_small.exr", np.zeros((10, 10, 3)))
    bad = np.full((24, 32, 3), 0.5)
    bad[0, 0, 0] = np.inf
    write_exr(rd / "z_inf.exr", bad)
    out = tmp_path / "out"
    r = _run("analyze", render_folder, "--out", out, "--workers", 2)
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    reasons = {d["file"]: d["reason"] for d in s["skipped"]}
    assert set(reasons) == {"z_text.exr", "z_trunc.exr", "z_small.exr", "z_inf.exr"}
    assert "wrong size" in reasons["z_small.exr"] and "Inf" in reasons["z_inf.exr"]
    assert s["n_renders"] == 12 and s["n_skipped"] == 4
    warnings = [line for line in r.output.splitlines() if line.startswith("ese: warning: skipped")]
    assert len(warnings) == 4
    assert "Traceback" not in r.output


@pytest.mark.parametrize("case", ["missing", "empty", "one", "badref", "nanref", "inside"])
def test_exit_code_2_with_one_line(tmp_path, render_folder, case):
    args = ["analyze"]
    if case == "missing":
        args += [tmp_path / "nope", "--out", tmp_path / "o"]
    elif case == "empty":
        (tmp_path / "empty").mkdir()
        args += [tmp_path / "empty", "--out", tmp_path / "o"]
    elif case == "one":
        d = tmp_path / "one"
        d.mkdir()
        write_exr(d / "a.exr", np.zeros((4, 4)))
        (d / "b.exr").write_text("junk")
        args += [d, "--reference", d / "a.exr", "--out", tmp_path / "o"]
    elif case == "badref":
        (tmp_path / "ref.exr").write_text("junk")
        args += [render_folder / "renders", "--reference", tmp_path / "ref.exr", "--out", tmp_path / "o"]
    elif case == "nanref":
        write_exr(tmp_path / "ref.exr", np.full((24, 32, 3), np.nan))
        args += [render_folder / "renders", "--reference", tmp_path / "ref.exr", "--out", tmp_path / "o"]
    elif case == "inside":
        args += [render_folder, "--out", render_folder / "analysis"]
    r = _run(*args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ese: error:"), r.output
    assert not (tmp_path / "o").exists()


def test_bad_option_value_is_one_line(render_folder, tmp_path):
    r = _run("analyze", render_folder, "--out", tmp_path / "o", "--convention", "fancy")
    assert r.exit_code == 2 and "convention must be one of" in r.output and "Traceback" not in r.output


def test_paper_convention_and_rgb(render_folder, tmp_path):
    r = _run("analyze", render_folder, "--out", tmp_path / "o", "--convention", "paper", "--color", "rgb", "--no-plots", "-q", "--workers", 1)
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["convention"] == "paper" and s["color"] == "rgb"
    # white noise sigma=0.1 per channel: the raw MSE; times the mean time 1.055 s beside it
    assert s["expected_mse"]["value"] == pytest.approx(0.01, rel=0.05)
    assert s["mse_x_mean_time"]["value"] == pytest.approx(s["expected_mse"]["value"] * 1.055, rel=1e-3)


def test_help_teaches():
    r = _run("analyze", "--help")
    assert r.exit_code == 0
    for word in ("--reference", "--convention", "--borders", "bootstrap-t", "luminance"):
        assert word in r.output


def _run_without(module, *argv):
    """``ese *argv`` in a fresh interpreter; it must succeed without ever importing ``module``."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        f"sys.argv = ['ese', *{[str(a) for a in argv]!r}]\n"
        "from ese_toolkit.cli import main\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        f"assert {module!r} not in sys.modules, '{module} imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_the_command_does_not_import_pandas(render_folder, tmp_path):
    """``ese analyze --out`` writes its tables without pandas (0.3 s of CPU a run); they read back as pandas wrote them."""
    out = tmp_path / "out"
    _run_without("pandas", "analyze", render_folder, "--out", out, "--quiet", "--workers", "1")
    from ese_toolkit.analysis import load

    a = load(out)
    pd.testing.assert_frame_equal(pd.read_csv(out / "ese.csv"), a.ese)
    a.ese.to_csv(tmp_path / "again.csv", index=False)
    assert (tmp_path / "again.csv").read_text() == (out / "ese.csv").read_text()


def test_no_plots_draws_nothing(render_folder, tmp_path):
    """--no-plots: no PNG files, a report of the tables only, and matplotlib never imported."""
    out = tmp_path / "out"
    _run_without("matplotlib", "analyze", render_folder, "--out", out, "--quiet", "--no-plots", "--workers", "1")
    assert not list(out.glob("*.png"))
    html = (out / "report.html").read_text()
    assert "<img " not in html and "no-figures" in html and "E[MSE]" in html


def _timed_folder(root, times, rng, *, shape=(12, 10, 3), sigma=(0.05, 0.2)):
    """Renders whose noise level varies per render, with their times in the file name; and the reference."""
    root.mkdir()
    ref = rng.uniform(0.2, 1.0, shape)
    write_exr(root / "reference.exr", ref)
    (root / "renders").mkdir()
    imgs = []
    for i, t in enumerate(times):
        img = ref + rng.normal(0.0, rng.uniform(*sigma), shape)
        write_exr(root / "renders" / f"x{i:02d}_sampleBudget_4_timeBudget_{t}.exr", img)
        imgs.append(img)
    return ref, imgs


def _plain_mse(ref, imgs):
    """The raw MSE as idiff/imgtool would average it: Rec. 709 luminance, mean over pixels of (x - ref)^2, mean over renders."""
    w = np.array([0.212671, 0.715160, 0.072169])
    y_ref = _read_back(ref) @ w
    return np.array([np.mean((_read_back(x) @ w - y_ref) ** 2) for x in imgs])


def _read_back(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)  # the EXRs hold float32 (write_exr's default)


@pytest.mark.parametrize("timed", [True, False])
def test_headline_is_the_raw_mse_with_or_without_times(tmp_path, timed):
    """Issue 21: E[MSE], renders.csv mse, RMSE, the console and the caption are the plain MSE; E[MSE] x mean time has its own line."""
    rng = np.random.default_rng(21)
    times = [round(t, 2) for t in rng.uniform(0.1, 0.6, 24)] if timed else []
    folder = tmp_path / "set"
    if timed:
        ref, imgs = _timed_folder(folder, times, rng)
    else:
        folder.mkdir()
        ref = rng.uniform(0.2, 1.0, (12, 10, 3))
        write_exr(folder / "reference.exr", ref)
        (folder / "renders").mkdir()
        imgs = [ref + rng.normal(0.0, rng.uniform(0.05, 0.2), ref.shape) for _ in range(24)]
        for i, img in enumerate(imgs):
            write_exr(folder / "renders" / f"x{i:02d}.exr", img)
    plain = _plain_mse(ref, imgs)
    out = tmp_path / "out"
    r = _run("analyze", folder, "--out", out, "--workers", 1, "--no-plots")
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    table = pd.read_csv(out / "renders.csv")
    np.testing.assert_allclose(table.mse, plain, rtol=1e-9)
    assert s["expected_mse"]["value"] == pytest.approx(plain.mean(), rel=1e-9)
    assert s["rmse"] == pytest.approx(np.sqrt(plain.mean()), rel=1e-9)
    assert f"E[MSE] = {plain.mean():.6g}" in r.output and f"RMSE = {np.sqrt(plain.mean()):.6g}" in r.output
    assert f"RMSE: {np.sqrt(plain.mean()):.3g}" in s["caption"]
    assert s["units"]["expected_mse"].startswith("MSE (raw")
    if timed:
        t_bar = float(np.mean(times))
        assert s["time_normalized"] is True and s["time_s"] == pytest.approx(t_bar, rel=1e-9)
        assert s["mse_x_mean_time"]["value"] == pytest.approx(plain.mean() * t_bar, rel=1e-9)
        assert s["mse_x_mean_time_unit"] == "MSE\u00b7s" and s["efficiency_unit"] == "1/(MSE\u00b7s)"
        assert s["efficiency"] == pytest.approx(1.0 / (plain.mean() * t_bar), rel=1e-9)
        lo, hi = s["mse_x_mean_time"]["low"], s["mse_x_mean_time"]["high"]
        assert lo < plain.mean() * t_bar < hi and "delta-method" in s["mse_x_mean_time"]["method"]
        np.testing.assert_allclose(table.mse_x_mean_time, plain * t_bar, rtol=1e-9)
        assert f"E[MSE] x mean time = {plain.mean() * t_bar:.6g} MSE\u00b7s" in r.output
        assert "spectra, ESE, SDpp and error images time-normalised" in r.output and "power x s" in r.output
        assert s["units"]["radial"] == "error power x s" and s["units"]["sdpp"] == "error x sqrt(s)"
        # the spectra are the ones time-normalised: the mean band's total power is E[MSE] x mean time (Parseval)
        radial = np.load(out / "radial.npz")["radial"]
        raw = _run("analyze", folder, "--out", tmp_path / "raw", "--workers", 1, "--no-plots", "-q", "--no-time-normalize")
        assert raw.exit_code == 0, raw.output
        np.testing.assert_allclose(radial, np.load(tmp_path / "raw" / "radial.npz")["radial"] * t_bar, rtol=1e-9)
        assert json.loads((tmp_path / "raw" / "summary.json").read_text())["expected_mse"]["value"] == pytest.approx(plain.mean(), rel=1e-9)
    else:
        assert "mse_x_mean_time" not in s and "efficiency" not in s and "mse_x_mean_time" not in table
        assert "E[MSE] x mean time" not in r.output and "time-normalised" not in r.output


# ------------------------------------------------------------------ issue 19: CLI habits


def _lum(x):
    return 0.212671 * x[..., 0] + 0.715160 * x[..., 1] + 0.072169 * x[..., 2]


def test_a_list_of_files_is_analysed_exactly(render_folder, tmp_path):
    files = sorted((render_folder / "renders").glob("*.exr"))
    picked = files[2:9]  # what an unquoted glob such as r_00[2-8].exr expands to
    r = _run("analyze", *picked, "--reference", render_folder / "reference.exr", "--out", tmp_path / "o", "--workers", 1, "--no-plots")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    table = pd.read_csv(tmp_path / "o" / "renders.csv")
    assert s["n_renders"] == 7 and list(table.file) == [p.name for p in picked]
    ref = _lum(read_image(render_folder / "reference.exr").pixels)
    plain = [float(np.mean((_lum(read_image(p).pixels) - ref) ** 2)) for p in picked]
    np.testing.assert_allclose(table.mse, plain, rtol=1e-6)
    np.testing.assert_allclose(s["expected_mse"]["value"], np.mean(plain), rtol=1e-6)


def test_a_folder_among_files_is_refused(render_folder, tmp_path):
    files = sorted((render_folder / "renders").glob("*.exr"))
    r = _run("analyze", files[0], render_folder, "--out", tmp_path / "o", "--workers", 1)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "RENDERS is one folder (or glob), or a list of render files" in lines[0]


def test_cache_line_only_when_something_was_reused(render_folder, tmp_path):
    first = _run("analyze", render_folder, "--out", tmp_path / "o", "--workers", 1, "--no-plots")
    assert first.exit_code == 0 and "reused" not in first.output, first.output
    again = _run("analyze", render_folder, "--out", tmp_path / "o", "--workers", 1, "--no-plots")
    assert again.exit_code == 0 and "reused 12 of 12 renders from the cache" in again.output, again.output


def test_compression_counts_every_render_beyond_the_header_sample(tmp_path):
    from ese_toolkit.analysis.layout import STORAGE_SAMPLE

    n = STORAGE_SAMPLE + 9
    r = np.random.default_rng(3)
    (tmp_path / "s" / "renders").mkdir(parents=True)
    write_exr(tmp_path / "s" / "reference.exr", np.full((8, 8, 3), 0.5))
    for i in range(n):
        write_exr(tmp_path / "s" / "renders" / f"r_{i:03d}.exr", 0.5 + r.normal(0, 0.1, (8, 8, 3)))
    res = _run("analyze", tmp_path / "s", "--out", tmp_path / "o", "--workers", 1, "--no-plots", "-q")
    assert res.exit_code == 0, res.output
    opts = json.loads((tmp_path / "o" / "options.json").read_text()) if (tmp_path / "o" / "options.json").is_file() else {}
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    compression = opts.get("compression") or summary.get("provenance", {}).get("compression") or summary.get("compression")
    assert compression == {"ZIP": n}


def test_s_of_equal_mse_renders_is_printed_as_0(tmp_path):
    # every render is the reference plus the same error pixels in another order: equal MSEs, up to summation order
    r = np.random.default_rng(4)
    (tmp_path / "s" / "renders").mkdir(parents=True)
    ref = np.full((16, 16, 3), 0.5)
    write_exr(tmp_path / "s" / "reference.exr", ref)
    err = r.normal(0, 0.1, (16, 16, 1)) * np.ones(3)
    for i in range(10):
        write_exr(tmp_path / "s" / "renders" / f"r_{i:03d}.exr", ref + np.roll(err, (i, 3 * i), axis=(0, 1)))
    res = _run("analyze", tmp_path / "s", "--out", tmp_path / "o", "--workers", 1, "--no-plots")
    assert res.exit_code == 0, res.output
    assert "   s = 0   " in res.output and ", s: 0)" in res.output, res.output
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["rmse_sd"] == 0.0
    mse = pd.read_csv(tmp_path / "o" / "renders.csv").mse
    assert 0 < np.std(np.sqrt(mse), ddof=1) < 1e-15  # the case is real: the MSEs differ in their last bits
