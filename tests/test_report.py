"""The HTML report: self-contained, holds the table, skipped files and provenance, and renders in a browser."""

from __future__ import annotations

import base64
import html
import re
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from ese_toolkit import __version__
from ese_toolkit.analysis import SkipWarning, analyze
from ese_toolkit.plots import save_analysis_plots
from ese_toolkit.render.toy import render_folder
from ese_toolkit.report import REPORT_FIGURES, render_report, write_report


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """pt (with one broken file, skipped) and mcmc on the toy scene, 16 renders of 32 x 24."""
    root = tmp_path_factory.mktemp("toy")
    out = {}
    for algo in ("pt", "mcmc"):
        d = render_folder(root / algo, algorithm=algo, runs=16, spp=2, width=32, height=24, seed=5, workers=1, progress=False)
        if algo == "pt":
            (d / "renders" / "pt_9999.exr").write_text("not an image")
            with pytest.warns(SkipWarning, match="pt_9999"):
                out[algo] = analyze(d, name=algo, workers=1)
        else:
            out[algo] = analyze(d, name=algo, workers=1)
    return out


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def _tags(text):
    p = _Tags()
    p.feed(text)
    return p.tags


def _assert_self_contained(text):
    tags = _tags(text)
    for tag, attrs in tags:
        assert tag not in ("script", "link", "iframe"), tag
        for key in ("src", "href"):
            v = attrs.get(key)
            assert v is None or v.startswith("data:"), (tag, key, v[:40])
    assert not re.search(r"url\(\s*['\"]?https?:", text)
    return [a["src"] for t, a in tags if t == "img"]


def test_side_by_side_report(toy, tmp_path):
    pt, mcmc = toy["pt"], toy["mcmc"]
    p = write_report([pt, mcmc], tmp_path / "sub" / "report.html")
    text = p.read_text()
    srcs = _assert_self_contained(text)
    assert len(srcs) == len(REPORT_FIGURES)
    for s in srcs:
        assert s.startswith("data:image/png;base64,")
        assert base64.b64decode(s.split(",", 1)[1]).startswith(b"\x89PNG")
    table = text[text.index("<table id='summary'>"): text.index("</table>")]
    for a in (pt, mcmc):
        e = a.expected_mse
        for number in (e.value, a.rmse, a.rmse_sd):
            assert f"{number:.4g}" in table
        assert f"[{e.low:.3g}, {e.high:.3g}]" in table  # the interval under its value
        assert f"<b>{a.name}</b>" in table and e.method in table
        assert a.caption in text
    assert f"{mcmc.expected_mse.value / pt.expected_mse.value:.3g}" in table  # ratio to the first
    assert "pt_9999.exr" in text and html.escape(pt.skipped[0][1]) in text  # skipped file and its reason
    assert f"of {pt.n + 1}" in table
    for item in (__version__, pt.options["input_dir"], pt.options["date"], "bootstrap", "files found"):
        assert item in text


def test_single_report_reuses_saved_figures_and_svg(toy, tmp_path):
    pt = toy["pt"]
    save_analysis_plots(pt, tmp_path, kinds=("ese", "mse"), dpi=50)
    text = write_report([pt], tmp_path / "report.html", assets=tmp_path).read_text()
    srcs = _assert_self_contained(text)
    ese_src = re.search(r"<img id='fig-ese' alt='[^']*' src='([^']*)'", text).group(1)
    assert ese_src == "data:image/png;base64," + base64.b64encode((tmp_path / "ese.png").read_bytes()).decode()
    # one analysis: no convergence figure (a slope -1 line through one point), a note instead
    assert "one analysis: its prediction" in text and len(srcs) == len(REPORT_FIGURES) - 1
    svg = render_report(pt, figure_format="svg")
    srcs = _assert_self_contained(svg)
    assert all(s.startswith("data:image/svg+xml;base64,") for s in srcs)
    assert b"<svg" in base64.b64decode(srcs[0].split(",", 1)[1])
    with pytest.raises(ValueError, match="figure_format"):
        render_report(pt, figure_format="gif")


def test_incomparable_analyses_say_why_instead_of_failing(toy):
    rng = np.random.default_rng(1)
    other = analyze([rng.normal(1, 0.1, (24, 32)) for _ in range(8)], np.ones((24, 32)), convention="paper", name="paper", workers=1)
    text = render_report([toy["mcmc"], other])
    assert "not drawn" in text and "convention" in text
    _assert_self_contained(text)


def test_mixed_time_normalisation_keeps_raw_ratio_and_refuses_shared_spectra(toy):
    """Issue 21: E[MSE] is raw in both, so the ratio and the convergence axis stay; the spectra and SDpp of a
    time-normalised and a raw analysis are not drawn on one axis, and the units note names which is which."""
    d = toy["mcmc"].options["input_dir"]
    raw = analyze(d, name="mcmc-raw", workers=1, time_normalize=False, examples=False)
    timed = toy["mcmc"]
    assert timed.options["time_normalized"] and not raw.options["time_normalized"]
    assert raw.expected_mse.value == pytest.approx(timed.expected_mse.value, rel=1e-12)
    text = render_report([timed, raw])
    figs = re.findall(r"<figure[^>]*>(.*?)</figure>", text, flags=re.S)
    conv = [f for f in figs if "Predicted convergence" in f][0]
    assert "<img" in conv  # one raw E[MSE] axis
    for heading in ("Error Spectrum Ensemble", "Standard deviation per pixel", "Mean 2D error power spectrum"):
        fig = [f for f in figs if heading in f][0]
        assert "<img" not in fig and "not drawn" in fig and "time normalisation differs" in fig, heading
    table = re.search(r"<table id='summary'>.*?</table>", text, flags=re.S).group(0)
    rows = re.findall(r"<tr>(.*?)</tr>", table, flags=re.S)[1:]
    ratio = [re.sub(r"<[^>]+>", "", r.rstrip().split("<td")[-2].split(">", 1)[1]) for r in rows]
    assert [float(v) for v in ratio] == pytest.approx([1.0, 1.0], rel=1e-3)  # same renders, same raw E[MSE]
    assert "id='mixed-units'" not in text and "Errors are time-normalised" not in text
    note = re.search(r"E\[MSE\], its interval, RMSE, s and the captions are the plain \(raw\) MSE[^<]*", text).group(0)
    assert "of mcmc are time-normalised" in note and "Those of the others are raw" in note
    same = render_report([timed, toy["pt"]])  # both time-normalised: everything drawn, the note says all
    assert "<img id='fig-ese'" in same and "<img id='fig-convergence'" in same and "of all analyses are time-normalised" in same


def test_mixed_relative_has_no_ratio_and_no_convergence(toy):
    """Relative and absolute E[MSE] are in different units: no ratio, no shared convergence axis."""
    d = toy["mcmc"].options["input_dir"]
    rel = analyze(d, name="mcmc-rel", workers=1, relative=True, examples=False)
    text = render_report([toy["mcmc"], rel])
    figs = re.findall(r"<figure[^>]*>(.*?)</figure>", text, flags=re.S)
    conv = [f for f in figs if "Predicted convergence" in f][0]
    assert "<img" not in conv and "not drawn" in conv and "relative" in conv
    assert "id='mixed-units'" in text and "not in one unit" in text


def test_summary_table_has_raw_mse_and_mse_x_mean_time(toy):
    a = toy["pt"]
    text = render_report([a], figures=False)
    table = re.search(r"<table id='summary'>.*?</table>", text, flags=re.S).group(0)
    assert "E[MSE] &times; mean t (MSE&middot;s)" in table
    cells = {k: float(v) for k, v in re.findall(r"<td class='num (\w+)'[^>]*>([^<]*)", table)}  # each value before its interval
    raw = float(np.mean(a.mse))
    assert cells["mse"] == pytest.approx(raw, rel=1e-3)
    assert cells["msetime"] == pytest.approx(raw * float(np.mean(a.time_s)), rel=1e-3)
    b2, var = a.bias_variance
    assert cells["bias2"] == pytest.approx(b2.value, rel=1e-3) and cells["variance"] == pytest.approx(var, rel=1e-3)
    assert cells["bias2"] + cells["variance"] == pytest.approx(raw, rel=2e-3)
    assert f"[{a.expected_mse.low:.3g}, {a.expected_mse.high:.3g}]" in table and f"[{b2.low:.3g}, {b2.high:.3g}]" in table
    caption = re.search(r"<div class='caption mono'>(.*?)</div>", text).group(1)
    assert f"RMSE: {np.sqrt(raw):.3g}" in caption


def test_not_independent_is_said_once(toy):
    import dataclasses

    pt = toy["pt"]  # a frozen Analysis: a changed copy
    a = dataclasses.replace(pt, options={**pt.options, "independence": {"independent": False, "message": "renders are not independent (same seed?): x = y"}})
    text = render_report([a])
    assert text.count("renders are not independent (same seed?): x = y") == 1 and "class='note independence'" in text


def test_provenance_lists_layout(toy):
    text = render_report([toy["pt"]])
    assert "error computed on" in text and "luminance" in text and "compression (renders)" in text


# --------------------------------------------------------------------- browser


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


_CHECK = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0 && i.naturalHeight > 0); });
  var d = document.createElement('div'); d.id = 'ese-check';
  d.textContent = (bad.length ? 'FAIL ' + bad.map(function (i) { return i.id; }).join(',') : 'OK') + ' ' + imgs.length;
  document.body.appendChild(d);
});
</script>"""


def _browser(html_path: Path, *args: str) -> subprocess.CompletedProcess:
    exe = _chromium()
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", *args, html_path.resolve().as_uri(),
        ]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _images_loaded(report: Path, tmp_path: Path) -> tuple[str, str]:
    """Load a copy with a checking script; returns the marker text and the browser log."""
    probe = tmp_path / f"probe_{report.stem}.html"
    probe.write_text(report.read_text().replace("</body>", _CHECK + "</body>"))
    r = _browser(probe, "--virtual-time-budget=10000", "--dump-dom")
    m = re.search(r'<div id="ese-check">([^<]*)</div>', r.stdout)
    assert m, r.stderr[-2000:]
    return m.group(1), r.stderr


@pytest.mark.browser
@pytest.mark.skipif(_chromium() is None, reason="headless chromium not installed (apt-get install chromium)")
def test_report_renders_every_figure_in_headless_chromium(toy, tmp_path):
    import dataclasses

    names = ("Blender Cycles (path tracing, 4 spp, seed set 1)", "Blender Cycles (path tracing, 4 spp, seed set 2, clamp 10)",
             "Blender Cycles (Metropolis light transport, 4 spp, seed set 3)")
    sets = [toy["pt"], toy["mcmc"], toy["pt"]]
    named = [dataclasses.replace(a, options={**a.options, "name": n}) for a, n in zip(sets, names)]
    report = write_report(named, tmp_path / "report.html")
    text = report.read_text()
    assert all(f"<b>{html.escape(n)}</b>" in text for n in names)  # whole in the table
    assert names[0] not in re.search(r"<h1>(.*?)</h1>", text).group(1)  # the heading is not a paragraph of names
    marker, log = _images_loaded(report, tmp_path)
    assert marker == f"OK {len(REPORT_FIGURES)}", marker
    assert "CONSOLE" not in log, [ln for ln in log.splitlines() if "CONSOLE" in ln]

    # the check itself catches a broken image
    broken = tmp_path / "broken.html"
    broken.write_text("<!doctype html><html><body><img id='x' src='data:image/png;base64,AAAA'></body></html>")
    assert _images_loaded(broken, tmp_path)[0] == "FAIL x 1"

    shot = tmp_path / "shot.png"
    r = _browser(report, f"--screenshot={shot}", "--window-size=1280,2400", "--hide-scrollbars")
    assert shot.is_file(), r.stderr[-2000:]
    import matplotlib.image as mpimg

    px = mpimg.imread(shot)[:, :, :3]
    assert px.shape[:2] == (2400, 1280)
    colourful = (px.max(axis=2) - px.min(axis=2)) > 0.25  # the plot lines and colour maps, not grey text
    assert colourful.mean() > 0.02
