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
