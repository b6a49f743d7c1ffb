"""--junit, $GITHUB_STEP_SUMMARY and compare --out (issue 19: CI outputs that CI systems read)."""

import json
import xml.etree.ElementTree as ET

import numpy as np
from typer.testing import CliRunner

from ese_toolkit import __version__
from ese_toolkit.cli.app import app
from ese_toolkit.independence import pixel_digest
from ese_toolkit.io import read_image, write_exr

runner = CliRunner()


def _run(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def _folder(root, *, factor=1.0, sigma=0.1, n=16, seed=0, shape=(16, 16, 3), lognormal=False):
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full(shape, 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        x = np.repeat(r.lognormal(0, 1.5, (*shape[:2], 1)) / np.exp(1.125), 3, axis=2) * 0.5 if lognormal else factor * ref + r.normal(0, sigma, shape)
        write_exr(root / "renders" / f"r_{i:03d}.exr", x)
    return root


def _cases(path):
    root = ET.parse(path).getroot()
    return {c.get("name"): [e.tag for e in c if e.tag != "system-out"] for c in root.iter("testcase")}, root


def test_check_junit_failure_exactly_when_biased_and_summary(tmp_path):
    summary = tmp_path / "summary.md"
    summary.write_text("earlier step\n")
    env = {"GITHUB_STEP_SUMMARY": str(summary)}
    ok = _run("check", _folder(tmp_path / "u", seed=1), "--out", tmp_path / "o1", "--junit", tmp_path / "u.xml", env=env)
    bad = _run("check", _folder(tmp_path / "b", factor=1.1, seed=2), "--out", tmp_path / "o2", "--junit", tmp_path / "b.xml", env=env)
    assert ok.exit_code == 0 and bad.exit_code == 1, (ok.output, bad.output)
    cases, root = _cases(tmp_path / "u.xml")
    assert cases == {"bias check": []} and root.get("tests") == "1" and root.get("failures") == "0"
    cases, root = _cases(tmp_path / "b.xml")
    assert cases == {"bias check": ["failure"]} and root.get("failures") == "1"
    fail = next(root.iter("failure"))
    assert fail.get("type") == "biased" and "rejected by" in fail.get("message") and "rejected by" in fail.text
    props = {p.get("name"): p.get("value") for p in root.iter("property")}
    assert props["verdict"] == "biased" and props["toolkit_version"] == __version__
    assert props["reference_digest"] == pixel_digest(read_image(tmp_path / "b" / "reference.exr").planes)
    text = summary.read_text()  # appended, not overwritten
    assert text.startswith("earlier step\n") and "### ese check: UNBIASED" in text and "### ese check: BIASED" in text
    assert text.index("UNBIASED") < text.index("### ese check: BIASED") and "rejected by" in text


def test_check_inconclusive_is_skipped_only_with_inconclusive_pass(tmp_path):
    d = _folder(tmp_path / "s", n=4, shape=(32, 32, 3), lognormal=True, seed=5)
    r = _run("check", d, "--out", tmp_path / "o1", "--junit", tmp_path / "f.xml")
    assert r.exit_code == 3, r.output
    assert _cases(tmp_path / "f.xml")[0] == {"bias check": ["failure"]}
    r = _run("check", d, "--out", tmp_path / "o2", "--junit", tmp_path / "p.xml", "--inconclusive", "pass")
    assert r.exit_code == 0, r.output
    cases, root = _cases(tmp_path / "p.xml")
    assert cases == {"bias check": ["skipped"]} and root.get("skipped") == "1" and root.get("failures") == "0"


def test_no_summary_without_the_variable(tmp_path):
    r = _run("check", _folder(tmp_path / "u", seed=1), "--out", tmp_path / "o")
    assert r.exit_code == 0 and not list(tmp_path.glob("*.md"))


def test_compare_out_on_a_pass_writes_report_and_verdict(tmp_path):
    a, b = _folder(tmp_path / "a", seed=1, n=20), _folder(tmp_path / "b", seed=2, n=20)
    summary = tmp_path / "summary.md"
    r = _run("compare", a, b, "--out", tmp_path / "art", "--junit", tmp_path / "c.xml", "--workers", 1, env={"GITHUB_STEP_SUMMARY": str(summary)})
    assert r.exit_code == 0 and r.output.startswith("PASS: E[MSE] ratio"), r.output
    v = json.loads((tmp_path / "art" / "verdict.json").read_text())
    assert v["verdict"] == "pass" and v["toolkit_version"] == __version__
    assert v["inputs"]["baseline"]["path"] == str(a.resolve()) and v["inputs"]["candidate"]["path"] == str(b.resolve())
    assert v["reference"]["digest"] == pixel_digest(read_image(a / "reference.exr").planes)
    html = (tmp_path / "art" / "report.html").read_text()
    assert "Verdict: PASS" in html and "id='bands'" in html and "Bias check of the candidate: UNBIASED" in html
    assert html.count("<h3>") >= 2 and "http://" not in html and html.count("<img ") >= 2  # both sides' provenance and figures
    assert (tmp_path / "art" / "bands.csv").is_file()
    cases, root = _cases(tmp_path / "c.xml")
    assert cases == {"ratio test": [], "bias check": []} and root.get("tests") == "2"
    s = summary.read_text()
    assert s.startswith("### ese compare: PASS") and f"[{v['low']:.4g}, {v['high']:.4g}]" in s and f"**{v['ratio']:.4g}**" in s


def test_compare_junit_fails_the_gate_that_failed(tmp_path):
    a = _folder(tmp_path / "a", seed=1, n=20)
    worse = _folder(tmp_path / "w", seed=2, n=20, sigma=0.2)  # 4x the MSE, unbiased
    biased = _folder(tmp_path / "x", seed=3, n=20, factor=1.1, sigma=0.05)
    r = _run("compare", a, worse, "--junit", tmp_path / "w.xml", "--workers", 1, "--out", tmp_path / "ow")
    assert r.exit_code == 1 and r.output.startswith("REGRESSION: "), r.output
    assert _cases(tmp_path / "w.xml")[0] == {"ratio test": ["failure"], "bias check": []}
    assert (tmp_path / "ow" / "report.html").is_file()
    r = _run("compare", a, biased, "--junit", tmp_path / "x.xml", "--workers", 1)
    assert r.exit_code == 1 and "BIASED CANDIDATE" in r.output, r.output
    assert r.output.count("BIASED CANDIDATE: ") == 1 and "BIASED CANDIDATE: improvement" not in r.output and "regression: " not in r.output.splitlines()[0]
    assert "1 pixels fail" not in r.output and "of 256 fail" in r.output  # the level and its count, not a pixel count
    cases = _cases(tmp_path / "x.xml")[0]
    assert cases["bias check"] == ["failure"] and cases["ratio test"] == []  # lower MSE with a bias: the ratio passes


def test_compare_out_inside_an_input_is_refused_before_work(tmp_path):
    a, b = _folder(tmp_path / "a", seed=1), _folder(tmp_path / "b", seed=2)
    r = _run("compare", a, b, "--out", a / "art", "--workers", 1)
    assert r.exit_code == 2 and r.output.startswith("ese: error: ") and "inside the input folder" in r.output
    assert not (a / "art").exists()
