import json
import math

import numpy as np
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import write_exr, write_sidecar

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _folder(root, *, sigma, bias=1.0, n=20, seed=0, time_s=None):
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((16, 16, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        p = root / "renders" / f"r_{i:03d}.exr"
        write_exr(p, bias * ref + r.normal(0, sigma, ref.shape))
        if time_s is not None:
            write_sidecar(p, time_s=time_s, spp=4)
    return root


def test_pass_exit_0_with_json(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1)
    b = _folder(tmp_path / "b", sigma=0.1, seed=2)
    r = _run("compare", a, b, "--json", tmp_path / "v.json", "--workers", 1)
    assert r.exit_code == 0, r.output
    assert r.output.startswith("PASS")
    v = json.loads((tmp_path / "v.json").read_text())
    assert v["verdict"] == "pass" and v["gate"] == "pass" and v["equal_time"] is False
    assert v["low"] < 1 < v["high"] and v["alpha"] == 0.01
    assert v["bias"]["verdict"] == "unbiased"
    assert {"band", "range", "ratio", "low", "high", "worse"} <= set(v["bands"][0])
    assert "equal-sample" in r.output


def test_regression_exit_1_and_saved_baseline(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1, time_s=1.0)
    b = _folder(tmp_path / "b", sigma=0.1 * math.sqrt(2), seed=2, time_s=1.0)
    saved = tmp_path / "a-analysis"
    assert _run("analyze", a, "--out", saved, "--workers", 1, "--no-plots", "-q").exit_code == 0
    r = _run("compare", saved, b, "--json", tmp_path / "v.json", "--save-dir", tmp_path / "art", "--workers", 1)
    assert r.exit_code == 1, r.output
    assert r.output.startswith("REGRESSION")
    v = json.loads((tmp_path / "v.json").read_text())
    assert v["verdict"] == "regression" and v["equal_time"] is True and v["metric"] == "E[MSE] x mean time"
    assert 1.6 < v["ratio"] < 2.5 and v["low"] > 1 and v["p_value"] < 0.01
    assert "automatic" in r.output
    files = [p.name for p in (tmp_path / "art").iterdir()]
    assert any(f.endswith("compare.png") for f in files) and any(f.endswith("bands.csv") for f in files)


def test_biased_candidate_exit_1(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1)
    b = _folder(tmp_path / "b", sigma=0.1, bias=0.9, seed=2)
    r = _run("compare", a, b, "--reference", a / "reference.exr", "--json", tmp_path / "v.json", "--workers", 1)
    assert r.exit_code == 1, r.output
    v = json.loads((tmp_path / "v.json").read_text())
    assert v["bias"]["verdict"] == "biased" and v["gate"] == "fail"
    assert "BIASED" in r.output


def test_improvement_exit_0(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.2, seed=1)
    b = _folder(tmp_path / "b", sigma=0.1, seed=2)
    r = _run("compare", a, b, "--workers", 1)
    assert r.exit_code == 0 and r.output.startswith("IMPROVEMENT"), r.output


def test_bad_input_exit_2_one_line(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1)
    odd = tmp_path / "odd"
    (odd / "renders").mkdir(parents=True)
    for i in range(3):
        write_exr(odd / "renders" / f"r_{i}.exr", np.full((8, 8, 3), 0.5) + i * 0.01)
    for args in (
        ("compare", a, tmp_path / "missing"),
        ("compare", a, odd, "--workers", 1),
        ("compare", a, a, "--alpha", "0"),
        ("compare", a, a, "--equal-time", "--workers", 1),
    ):
        r = _run(*args)
        assert r.exit_code == 2, (args, r.output)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("ese: error: "), r.output


def _heavy_folder(root, *, n=40, seed=0, tau=1.0):
    """Renders whose per-render noise scale is log-normal: MSE values far too skewed for N=40."""
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((16, 16, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        s = 0.1 * math.exp(tau * r.normal() - tau * tau)
        write_exr(root / "renders" / f"r_{i:03d}.exr", ref + r.normal(0, s, ref.shape))
    return root


def test_inconclusive_exit_3_or_0_by_policy(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1, n=40)
    b = _heavy_folder(tmp_path / "b", seed=4)
    r = _run("compare", a, b, "--json", tmp_path / "v.json", "--workers", 1)
    assert r.exit_code == 3, r.output
    assert r.output.startswith("INCONCLUSIVE") and "add renders" in r.output
    v = json.loads((tmp_path / "v.json").read_text())
    assert v["verdict"] == "inconclusive" and v["gate"] == "fail" and v["inconclusive"] == "fail"
    assert v["candidate"]["tail"]["reliable"] is False and v["candidate"]["tail"]["renders_needed"] > 40
    assert v["alpha_ratio"] == v["alpha_bias"] == 0.005
    r = _run("compare", a, b, "--inconclusive", "pass", "--workers", 1, "-q")
    assert r.exit_code == 0 and r.output.startswith("INCONCLUSIVE"), r.output
    r = _run("compare", a, b, "--inconclusive", "maybe", "--workers", 1)
    assert r.exit_code == 2 and r.output.startswith("ese: error: "), r.output


def test_saved_candidate_is_bias_checked_on_its_renders(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1)
    saved = tmp_path / "a-analysis"
    assert _run("analyze", a, "--out", saved, "--workers", 1, "--no-plots", "-q").exit_code == 0
    r = _run("compare", a, saved, "--json", tmp_path / "v.json", "--workers", 1)
    assert r.exit_code == 0, r.output
    v = json.loads((tmp_path / "v.json").read_text())
    assert v["verdict"] == "pass" and v["ratio"] == 1.0 and v["bias"]["verdict"] == "unbiased"
    assert "re-read" in r.output
    # renders gone: the bias check is skipped and says why
    for p in (a / "renders").glob("*.exr"):
        p.rename(p.with_suffix(".moved"))
    r = _run("compare", saved, saved, "--json", tmp_path / "v2.json", "--workers", 1)
    assert r.exit_code == 0, r.output
    v = json.loads((tmp_path / "v2.json").read_text())
    assert v["bias"] is None and v["alpha_ratio"] == 0.01 and "no longer in" in r.output
