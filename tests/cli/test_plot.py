"""`ese plot` and `ese report` on saved analyses."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from ese_toolkit.analysis import analyze, load
from ese_toolkit.cli.app import app
from ese_toolkit.plots import PLOT_KINDS
from ese_toolkit.render.toy import render_folder
from ese_toolkit.report import REPORT_FIGURES

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """Two saved analyses (pt, mcmc; 12 renders of 24 x 16), without their plots."""
    root = tmp_path_factory.mktemp("cli")
    out = []
    for algo in ("pt", "mcmc"):
        d = render_folder(root / algo, algorithm=algo, runs=12, spp=2, width=24, height=16, seed=1, workers=1, progress=False)
        out.append(analyze(d, name=algo, workers=1).save(root / f"an-{algo}", plots=False, report=False))
    return out


def test_plot_compares_analyses_in_each_format(saved, tmp_path):
    for suffix, magic in ((".pdf", b"%PDF"), (".svg", b"<?xml"), (".png", b"\x89PNG")):
        out = tmp_path / f"ese{suffix}"
        r = _run("plot", *saved, "-o", out)
        assert r.exit_code == 0, r.output
        assert out.read_bytes().startswith(magic) and f"wrote {out}" in r.output


def test_plot_kinds(saved, tmp_path):
    r = _run("plot", *saved, "--kind", "all", "-o", tmp_path / "figs" / "cmp.png", "--dpi", 60)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(f"cmp_{k}.png" for k in PLOT_KINDS)
    r = _run("plot", saved[0], "--kind", "convergence", "--budget", "samples", "--width", "double", "-o", tmp_path / "c.svg")
    assert r.exit_code == 0, r.output
    r = _run("plot", *saved, "--kind", "sdpp", "--vmax", "0.5", "--width", "5", "-o", tmp_path / "s.png", "--dpi", 50)
    assert r.exit_code == 0, r.output
    import matplotlib.image as mpimg

    assert mpimg.imread(tmp_path / "s.png").shape[1] == 250  # 5 in at 50 dpi


@pytest.mark.parametrize(
    "args, word",
    [
        (["-o", "fig.jpg"], ".pdf, .svg or .png"),
        (["--kind", "pie", "-o", "f.png"], "--kind"),
        (["--budget", "weeks", "--kind", "convergence", "-o", "f.png"], "budget"),
        (["--width", "huge", "-o", "f.png"], "--width"),
        (["--vmax", "-1", "--kind", "sdpp", "-o", "f.png"], "vmax"),
    ],
)
def test_plot_user_errors_are_one_line(saved, tmp_path, args, word):
    r = _run("plot", saved[0], *[a if not a.startswith("f") else tmp_path / a for a in args])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ese: error:") and word in lines[0], r.output


def test_plot_refuses_a_folder_that_is_no_analysis(tmp_path):
    r = _run("plot", tmp_path, "-o", tmp_path / "f.png")
    assert r.exit_code == 2 and "not a saved analysis" in r.output


def test_report_side_by_side_and_single(saved, tmp_path):
    out = tmp_path / "cmp.html"
    r = _run("report", *saved, "-o", out, "--title", "pt against mcmc")
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert "<title>pt against mcmc</title>" in text and text.count("data:image/png;base64,") == len(REPORT_FIGURES)
    for a in map(load, saved):
        assert a.caption in text
    r = _run("report", saved[0], "-o", tmp_path / "one.html", "--svg")
    assert r.exit_code == 0, r.output
    assert "data:image/svg+xml;base64," in (tmp_path / "one.html").read_text()


def test_help_teaches_the_kinds():
    r = _run("plot", "--help")
    assert r.exit_code == 0
    for k in (*PLOT_KINDS, "all", "column", "double"):
        assert k in r.output
    r = _run("report", "--help")
    assert r.exit_code == 0 and "self-contained" in r.output


@pytest.fixture(scope="module")
def conv_folder(tmp_path_factory):
    """A folder written as `ese convergence --out` writes it (toy IS at 1, 4, 16 spp, 8 x 8, 12 renders), named Cycles-style."""
    from ese_toolkit.rates import convergence
    from ese_toolkit.render.toy import reference, render

    sets = [[render("is", width=8, height=8, spp=s, seed=10_000 * s + k) for k in range(12)] for s in (1, 4, 16)]
    c = convergence(sets, reference=reference(8, 8), budgets=[1, 4, 16], n_boot=100, workers=1,
                    label="Blender Cycles (path tracing, seed set 2)")
    return c.save(tmp_path_factory.mktemp("conv") / "conv", plots=False)


def test_plot_and_report_draw_a_convergence_folder(conv_folder, saved, tmp_path):
    import json

    r = _run("plot", conv_folder, "-o", tmp_path / "c.png", "--dpi", 60)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    r = _run("report", conv_folder, "-o", tmp_path / "c.html")
    assert r.exit_code == 0, r.output
    text = (tmp_path / "c.html").read_text()
    d = json.loads((conv_folder / "convergence.json").read_text())
    assert "<table id='rates'>" in text and "<table id='convergence-sets'>" in text and "id='fig-convergence-study'" in text
    assert f"{d['beta']['value']:.3f}" in text and "Blender Cycles (path tracing, seed set 2)" in text
    assert text.count("<tr>") >= 1 + 3  # one rate row, three set rows
    r = _run("report", saved[0], conv_folder, "-o", tmp_path / "both.html")  # an analysis and a convergence study on one page
    assert r.exit_code == 0, r.output
    both = (tmp_path / "both.html").read_text()
    assert "<table id='summary'>" in both and "<table id='rates'>" in both
    r = _run("plot", saved[0], conv_folder, "-o", tmp_path / "x.png")
    assert r.exit_code == 2 and "not both" in r.output


def test_plot_refusal_names_the_time_normalize_option(saved, tmp_path):
    from ese_toolkit.analysis import load as load_analysis

    a = load_analysis(saved[0])
    raw = analyze(a.options["input_dir"], name="raw", workers=1, time_normalize=False, examples=False)
    raw_dir = raw.save(tmp_path / "raw", plots=False, report=False)
    r = _run("plot", saved[0], raw_dir, "-o", tmp_path / "m.png")
    assert r.exit_code == 2
    assert "--time-normalize" in r.output and "--time-normalized" not in r.output, r.output
