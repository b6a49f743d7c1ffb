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
    assert list(table.columns) == ["file", "mse", "rmse", "time_s", "spp"]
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
    # white noise sigma=0.1 per channel, time-normalised by the mean time 1.055 s
    assert s["expected_mse"]["value"] == pytest.approx(0.01 * 1.055, rel=0.05)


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
