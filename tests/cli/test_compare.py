import json
import math

import numpy as np
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import write_exr, write_sidecar

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _folder(root, *, sigma, bias=1.0, n=20, seed=0, time_s=None, spp=4, level=0.5):
    """Renders of a constant image; ``time_s`` one time for all, or one per render (sidecars with ``spp``)."""
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((16, 16, 3), level)
    write_exr(root / "reference.exr", ref)
    times = None if time_s is None else np.broadcast_to(np.asarray(time_s, dtype=float), (n,))
    for i in range(n):
        p = root / "renders" / f"r_{i:03d}.exr"
        write_exr(p, bias * ref + r.normal(0, sigma, ref.shape))
        if times is not None:
            write_sidecar(p, time_s=float(times[i]), spp=spp)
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
    # both at 4 spp: equal samples, the time ratio reported on its own
    assert v["verdict"] == "regression" and v["equal_time"] is False and v["metric"] == "E[MSE]" and v["mode"] == "equal samples"
    assert 1.6 < v["ratio"] < 2.5 and v["low"] > 1 and v["p_value"] < 0.01
    assert "equal-sample comparison (automatic): both sides at 4 spp" in r.output
    assert v["timing"]["ratio"] == 1.0 and v["timing"]["label"] == "timing measured in two runs"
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


def _two_run_times(seed, mean, n=20):
    """Render times of one run: gamma with a 40% spread around ``mean`` seconds."""
    return np.random.default_rng(seed).gamma(6.25, mean / 6.25, n)


def test_same_build_two_runs_passes_in_either_order(tmp_path):
    """Issue 21: same build and spp, new seeds, timed in two runs (0.17 s and 0.25 s means): PASS both ways, not REGRESSION/IMPROVEMENT."""
    a = _folder(tmp_path / "a", sigma=0.1, seed=1, time_s=_two_run_times(11, 0.17))
    b = _folder(tmp_path / "b", sigma=0.1, seed=2, time_s=_two_run_times(12, 0.25))
    for x, y, name in ((a, b, "ab"), (b, a, "ba")):
        r = _run("compare", x, y, "--json", tmp_path / f"{name}.json", "--workers", 1)
        assert r.exit_code == 0 and r.output.startswith("PASS"), r.output
        v = json.loads((tmp_path / f"{name}.json").read_text())
        assert v["mode"] == "equal samples" and "both sides at 4 spp" in v["mode_reason"]
        t = v["timing"]
        assert t["label"] == "timing measured in two runs" and t["low"] < t["ratio"] < t["high"]
        assert (t["ratio"] > 1.2) == (name == "ab") and "time ratio candidate/baseline" in r.output and "not part of the verdict" in r.output
        assert any("coefficient of variation" in w for w in v["warnings"]) and any(f"warning: {w}" in r.output for w in v["warnings"])
        assert v["inputs"]["baseline"]["path"] == str(x.resolve()) and v["inputs"]["candidate"]["path"] == str(y.resolve())
        assert v["reference"]["verified"] and len(v["reference"]["digest"]) == 32 and v["toolkit_version"]
    # asked for equal time: the metric is E[MSE] x mean time, the product of the MSE ratio and the time ratio
    r = _run("compare", a, b, "--equal-time", "--json", tmp_path / "et.json", "--workers", 1)
    v = json.loads((tmp_path / "et.json").read_text())
    e = json.loads((tmp_path / "ab.json").read_text())
    assert v["mode"] == "equal time" and "asked for" in v["mode_reason"] and "rests on the timing of two runs" in r.output
    assert math.isclose(v["ratio"], e["ratio"] * e["timing"]["ratio"], rel_tol=1e-9)
    assert any("come from two runs" in w for w in v["warnings"])


def test_spp_differ_with_times_is_equal_time(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.2, seed=1, time_s=0.4, spp=16)
    b = _folder(tmp_path / "b", sigma=0.2 * math.sqrt(4), seed=2, time_s=0.1, spp=4)  # a quarter of the spp: 4x MSE in 1/4 the time
    r = _run("compare", a, b, "--json", tmp_path / "v.json", "--workers", 1)
    v = json.loads((tmp_path / "v.json").read_text())
    assert v["mode"] == "equal time" and "spp differ (16 vs 4 spp)" in v["mode_reason"], r.output
    assert v["low"] < 1 < v["high"] and r.exit_code == 0 and r.output.startswith("PASS"), r.output
    r = _run("compare", a, b, "--equal-samples", "--workers", 1)
    assert r.exit_code == 1 and r.output.startswith("REGRESSION") and "different sample budgets" in r.output, r.output


def test_different_references_exit_2_unless_allowed(tmp_path):
    a = _folder(tmp_path / "a", sigma=0.1, seed=1)
    b = _folder(tmp_path / "b", sigma=0.1, seed=2, level=0.8)  # another scene
    r = _run("compare", a, b, "--workers", 1)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("ese: error: ") and "different references" in lines[0], r.output
    r = _run("compare", a, b, "--allow-different-references", "--json", tmp_path / "v.json", "--workers", 1)
    assert r.exit_code in (0, 1, 3) and "different references" in r.output, r.output
    v = json.loads((tmp_path / "v.json").read_text())
    assert any("different references" in w for w in v["warnings"]) and v["reference"]["baseline"]["digest"] != v["reference"]["candidate"]["digest"]
