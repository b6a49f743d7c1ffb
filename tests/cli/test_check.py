import json

import numpy as np
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import read_image, write_exr

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _biased(root, factor=1.1, n=12, seed=3):
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((24, 32, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        write_exr(root / "renders" / f"r_{i:03d}.exr", factor * ref + r.normal(0, 0.1, ref.shape))
    return root


def test_unbiased_exit_0_and_files(render_folder, tmp_path):
    out = tmp_path / "out"
    r = _run("check", render_folder, "--out", out, "--json", tmp_path / "v.json", "--no-screen")
    assert r.exit_code == 0, r.output
    assert r.output.startswith("UNBIASED")
    for f in ("p_map.exr", "p_adjusted.exr", "p_hist.png", "verdict.json"):
        assert (out / f).is_file(), f
    v = json.loads((out / "verdict.json").read_text())
    assert v == json.loads((tmp_path / "v.json").read_text())
    assert v["verdict"] == "unbiased" and v["passed"] is True and v["correction"] == "sidak"
    assert v["alpha"] == 0.01 and v["n_tests"] == 24 * 32 and v["failing_share"] == 0.0
    assert v["image_test"]["p_value"] >= 0.005 and v["n_renders"] == 12
    assert read_image(out / "p_map.exr").pixels.shape == (24, 32, 1)


def test_biased_exit_1_after_verdict(tmp_path):
    d = _biased(tmp_path / "b")
    r = _run("check", d / "renders", "--reference", d / "reference.exr", "--out", tmp_path / "out", "--correction", "bh", "--tile", "4")
    assert r.exit_code == 1, r.output
    assert r.output.startswith("BIASED")
    v = json.loads((tmp_path / "out" / "verdict.json").read_text())
    assert v["verdict"] == "biased" and v["correction"] == "bh" and v["tile"] == 4
    assert v["n_tests"] == 6 * 8 and v["failing_share"] == 1.0
    assert v["image_test"]["relative_bias"] > 0.09


def test_welch_with_reference_runs(render_folder, tmp_path):
    d = _biased(tmp_path / "runs", factor=1.0, n=10, seed=9)
    r = _run("check", render_folder / "renders", "--reference-runs", d / "renders", "--out", tmp_path / "out", "--color", "rgb", "--no-screen", "--tile", "1")
    assert r.exit_code == 0, r.output
    v = json.loads((tmp_path / "out" / "verdict.json").read_text())
    assert v["test"] == "welch" and v["n_reference"] == 10 and v["n_tests"] == 24 * 32 * 3


def test_bad_input_exit_2_one_line(render_folder, tmp_path):
    for args in (
        ("check", tmp_path / "missing", "--out", tmp_path / "o"),
        ("check", render_folder, "--alpha", "2", "--out", tmp_path / "o"),
        ("check", render_folder, "--test", "welch", "--out", tmp_path / "o"),
        ("check", render_folder, "--correction", "holm", "--out", tmp_path / "o"),
        ("check", render_folder, "--out", render_folder / "inside"),
        ("check", render_folder, "--inconclusive", "maybe", "--out", tmp_path / "o"),
        ("check", render_folder, "--max-value", "-1", "--out", tmp_path / "o"),
    ):
        r = _run(*args)
        assert r.exit_code == 2, (args, r.output)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("ese: error: "), r.output
        assert "Traceback" not in r.output
    assert not (render_folder / "inside").exists()


def test_help_teaches():
    r = _run("check", "--help")
    assert r.exit_code == 0 and "Exit codes" in r.output and "--reference-runs" in r.output
    assert "3 inconclusive" in r.output and "--inconclusive" in r.output and "--max-value" in r.output


def _skewed(root, n=4, seed=5):
    """Renders whose pixels are far too skewed for N = 4 (lognormal, sigma 1.5): no calibrated verdict."""
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((32, 32, 3), 1.0)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        write_exr(root / "renders" / f"r_{i:03d}.exr", np.repeat(r.lognormal(0, 1.5, (32, 32, 1)) / np.exp(1.125), 3, axis=2))
    return root


def test_inconclusive_exit_3_or_0_on_request(tmp_path):
    d = _skewed(tmp_path / "s")
    r = _run("check", d, "--out", tmp_path / "o1")
    assert r.exit_code == 3, r.output
    assert r.output.startswith("INCONCLUSIVE") and "BIASED" not in r.output
    assert "renders" in r.output  # says how many would settle it
    v = json.loads((tmp_path / "o1" / "verdict.json").read_text())
    assert v["verdict"] == "inconclusive" and v["passed"] is False and v["inconclusive_reasons"] and v["renders_needed"] > 4
    r = _run("check", d, "--out", tmp_path / "o2", "--inconclusive", "pass", "--quiet")
    assert r.exit_code == 0 and r.output.startswith("INCONCLUSIVE"), r.output


def test_constant_region_below_the_reference_with_max_value(tmp_path):
    # every render shows a 4x4 emitter at 4.0 where the reference has 5.0; --max-value bounds the values
    r = np.random.default_rng(2)
    d = tmp_path / "e"
    (d / "renders").mkdir(parents=True)
    ref = np.full((32, 32, 3), 1.0)
    ref[8:12, 8:12] = 5.0
    write_exr(d / "reference.exr", ref)
    for i in range(16):
        x = np.repeat(r.poisson(2.0, (32, 32, 1)) / 2.0, 3, axis=2)
        x[8:12, 8:12] = 4.0
        write_exr(d / "renders" / f"r_{i:03d}.exr", x)
    res = _run("check", d, "--out", tmp_path / "o", "--max-value", "6")
    assert res.exit_code == 1 and res.output.startswith("BIASED"), res.output
    v = json.loads((tmp_path / "o" / "verdict.json").read_text())
    assert v["zero_variance"]["failing"] > 0 and any(lv["n_constant"] for lv in v["levels"])


# ------------------------------------------------------------------ issue 21


def _black(root, n=12):
    """A renderer that writes black: n identical all-zero renders against a positive reference and its std image."""
    (root / "renders").mkdir(parents=True)
    ref = np.full((16, 16, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    write_exr(root.parent / "std.exr", np.full((16, 16, 3), 0.5))
    for i in range(n):
        write_exr(root / "renders" / f"r_{i:03d}.exr", np.zeros_like(ref))
    return root


def test_black_renders_are_biased_with_the_reference_variance_and_a_setup_error_without(tmp_path):
    d = _black(tmp_path / "k")
    r = _run("check", d, "--reference-std", tmp_path / "std.exr", "--reference-n", 4096, "--out", tmp_path / "o1")
    assert r.exit_code == 1 and r.output.startswith("BIASED: all 12 renders are identical"), r.output
    v = json.loads((tmp_path / "o1" / "verdict.json").read_text())
    assert v["verdict"] == "biased" and "whole image" in v["rejected_by"] and v["image_test"]["relative_bias"] == -1.0
    for extra in ((), ("--inconclusive", "pass")):  # never a pass, whatever --inconclusive says
        r = _run("check", d, "--out", tmp_path / "o2", *extra)
        assert r.exit_code == 2, r.output
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("ese: error: all 12 renders are identical"), r.output
    # copies of one unbiased render (a fixed seed) are within the reference's noise: still no pass
    one = 0.5 + np.random.default_rng(1).normal(0, 0.02, (16, 16, 3))
    for f in (d / "renders").iterdir():
        write_exr(f, one)
    r = _run("check", d, "--reference-std", tmp_path / "std.exr", "--reference-n", 4096, "--out", tmp_path / "o3", "--inconclusive", "pass")
    assert r.exit_code == 2 and "within the reference's own noise" in r.output, r.output


def _deterministic(root, offset):
    """Renders that agree to 1e-9 and a float32 reference ``offset`` (relative) off, as a float32 film leaves it."""
    r = np.random.default_rng(4)
    (root / "renders").mkdir(parents=True)
    ref = np.full((16, 16, 3), 0.4154547)
    write_exr(root / "reference.exr", (ref * (1 + offset)).astype(np.float32))
    for i in range(24):
        x = ref + r.normal(0, 1e-9, ref.shape)
        x[:, 8:] = 1.0 + r.normal(0, 0.1, (16, 8, 3))
        write_exr(root / "renders" / f"r_{i:03d}.exr", x)
    ref[:, 8:] = 1.0
    write_exr(root / "reference.exr", (ref * np.where(np.arange(16) < 8, 1 + offset, 1.0)[None, :, None]).astype(np.float32))
    return root


def test_reference_precision_and_spp_options(tmp_path):
    from ese_toolkit.independence import pixel_digest

    d = _deterministic(tmp_path / "d", 1e-4)
    r = _run("check", d, "--out", tmp_path / "o1", "--verbose")
    assert r.exit_code == 0 and r.output.startswith("UNBIASED"), r.output
    assert "reference precision: differences within 0.000977" in r.output and "coverage (share of pixels tested)" in r.output
    v = json.loads((tmp_path / "o1" / "verdict.json").read_text())
    assert v["reference_precision"] == (16384 + 1) * 2.0**-24 and v["reference_spp"] is None
    assert v["coverage"]["any"] == 1.0 and "rule" in v["coverage"] and v["rejected_by"] == []
    assert v["inputs"]["reference"].endswith("reference.exr") and len(v["inputs"]["render_files"]) == 24
    assert v["reference_digest"] == pixel_digest(read_image(d / "reference.exr").planes) and v["toolkit_version"]
    r = _run("check", d, "--out", tmp_path / "o2", "--reference-spp", "256")  # (256 + 1) 2^-24 = 1.5e-5 < 1e-4
    assert r.exit_code == 1 and r.output.startswith("BIASED: rejected by the"), r.output
    assert json.loads((tmp_path / "o2" / "verdict.json").read_text())["reference_spp"] == 256
    r = _run("check", d, "--out", tmp_path / "o3", "--reference-precision", "0")
    assert r.exit_code == 1, r.output
    r = _run("check", d, "--out", tmp_path / "o4", "--reference-precision", "-1")
    assert r.exit_code == 2 and "--reference-precision must be" in r.output


def test_a_whole_image_rejection_tells_one_story(tmp_path):
    # lognormal renders too skewed for most tiles at N = 24, 3% too dark everywhere: only the image mean rejects
    r = np.random.default_rng(6)
    (tmp_path / "s" / "renders").mkdir(parents=True)
    write_exr(tmp_path / "s" / "reference.exr", np.ones((32, 32, 3)))
    for i in range(24):
        write_exr(tmp_path / "s" / "renders" / f"r_{i:03d}.exr", np.repeat(0.85 * r.lognormal(0, 1.0, (32, 32, 1)) / np.exp(0.5), 3, axis=2))
    res = _run("check", tmp_path / "s", "--out", tmp_path / "o")
    assert res.exit_code == 1 and res.output.startswith("BIASED"), res.output
    assert "0 elements fail" not in res.output and "max |t| = 0," not in res.output and "global p = 0 " not in res.output
    assert "\n  inconclusive:" not in res.output
    v = json.loads((tmp_path / "o" / "verdict.json").read_text())
    assert v["rejected_by"] and (tmp_path / "o" / "t_map.exr").is_file()


# ------------------------------------------------------------------ issue 19


def test_quiet_default_three_lines_and_verbose_table(tmp_path):
    d = _biased(tmp_path / "b")
    r = _run("check", d / "renders", "--reference", d / "reference.exr", "--out", tmp_path / "o1")
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) <= 3 and lines[0].startswith("BIASED: rejected by"), r.output
    assert "global p" in lines[1] and "--verbose" in lines[-1] and "2x2 tiles:" not in r.output
    v = _run("check", d / "renders", "--reference", d / "reference.exr", "--out", tmp_path / "o2", "--verbose")
    vlines = [ln for ln in v.output.splitlines() if ln.strip()]
    assert v.exit_code == 1 and vlines[0] == lines[0] and len(vlines) > 6
    levels = json.loads((tmp_path / "o2" / "verdict.json").read_text())["levels"]
    for lv in levels:  # one line per tile level, with its counts
        name = "pixels" if lv["tile"] == 1 else f"{lv['tile']}x{lv['tile']} tiles"
        assert any(x.strip().startswith(f"{name}: {lv['n_tested']} of {lv['n_elements']} t-tested") for x in vlines), (name, v.output)
    q = _run("check", d / "renders", "--reference", d / "reference.exr", "--out", tmp_path / "o3", "-q")
    assert [ln for ln in q.output.splitlines() if ln.strip()] == lines[:1]


def test_a_list_of_files_is_checked_exactly(render_folder, tmp_path):
    files = sorted((render_folder / "renders").glob("*.exr"))[:8]
    r = _run("check", *files, "--reference", render_folder / "reference.exr", "--out", tmp_path / "o", "--no-screen")
    assert r.exit_code == 0 and r.output.startswith("UNBIASED"), r.output
    v = json.loads((tmp_path / "o" / "verdict.json").read_text())
    assert v["n_renders"] == 8 and v["inputs"]["render_files"] == [p.name for p in files]


def test_errors_use_the_option_names(render_folder, tmp_path):
    r = _run("check", render_folder / "renders", "--out", tmp_path / "o")  # no reference.exr beside a bare folder
    assert r.exit_code == 2 and "give --reference (or --reference-runs)" in r.output and "reference_runs" not in r.output, r.output
    r = _run("analyze", render_folder, "--workers", 0, "--out", tmp_path / "o2")
    assert r.exit_code == 2 and "--workers must be a positive integer; got 0" in r.output and "None" not in r.output, r.output
    r = _run("check", render_folder, "--tile", "0", "--out", tmp_path / "o3")
    assert r.exit_code == 2 and r.output.startswith("ese: error: --tile must be") and "None" not in r.output, r.output


def test_the_output_folder_is_checked_before_any_work(render_folder, tmp_path):
    afile = tmp_path / "taken"
    afile.write_text("x")
    files = sorted(str(p) for p in (render_folder / "renders").glob("*.exr"))
    for args, says in (
        (("check", tmp_path / "missing", "--out", afile), "is a file, not a folder"),  # before the missing renders are noticed
        (("check", *files, "--out", render_folder / "renders" / "o"), "is inside the input folder"),  # the folder of listed files
        (("check", f"{render_folder}/renders/*.exr", "--out", render_folder / "renders" / "o"), "is inside the input folder"),
    ):
        r = _run(*args)
        assert r.exit_code == 2, r.output
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and says in lines[0], r.output
    assert not (render_folder / "renders" / "o").exists()


def test_json_and_junit_files_are_never_written_into_the_input(render_folder, tmp_path):
    for opt in ("--json", "--junit"):
        r = _run("check", render_folder, "--out", tmp_path / "o", opt, render_folder / "renders" / "v.txt")
        assert r.exit_code == 2 and "is inside the input folder" in r.output, r.output
        assert not (render_folder / "renders" / "v.txt").exists() and not (tmp_path / "o").exists()
