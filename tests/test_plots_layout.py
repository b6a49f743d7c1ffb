"""The fixed layout (issue 12): nothing clipped or overlapping, plain-text labels, the default ticks, the PNGs as written."""

from __future__ import annotations

import io

import numpy as np
import pytest

from ese_toolkit import plots
from ese_toolkit.analysis import analyze
from ese_toolkit.plots.style import log_axis, plain_math
from ese_toolkit.render.toy import render_folder


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """pt and mcmc on the toy scene, 12 renders of 40 x 24 (times and spp, time-normalised), with example images."""
    root = tmp_path_factory.mktemp("toy")
    out = {}
    for algo in ("pt", "mcmc"):
        d = render_folder(root / algo, algorithm=algo, runs=12, spp=2, width=40, height=24, seed=11, workers=1, progress=False)
        out[algo] = analyze(d, name=f"toy {algo}", workers=1)
    return out


@pytest.fixture(scope="module")
def zero():
    """Every render equal to the reference (their own mean: a render equal to a given reference is skipped as the reference): zero error everywhere."""
    ref = np.full((10, 14), 0.5)
    with pytest.warns(Warning):  # identical renders are flagged as not independent
        return analyze([ref.copy() for _ in range(5)], None, name="zero", workers=1)


def _drawn(fig):
    """Draw on the figure's Agg canvas (as saving does) and return its renderer."""
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _inside(box, fig_box, tol=1.0):
    return box.x0 >= fig_box.x0 - tol and box.y0 >= fig_box.y0 - tol and box.x1 <= fig_box.x1 + tol and box.y1 <= fig_box.y1 + tol


def _overlap(a, b):
    return min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5 and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5


def _figures(items):
    return {k: plots.make_figure(k, items) for k in plots.ANALYSIS_PLOTS}


@pytest.mark.parametrize("which", ["pt", "both"])
def test_every_label_tick_title_and_legend_inside_the_figure(toy, which):
    items = [toy["pt"]] if which == "pt" else [toy["pt"], toy["mcmc"]]
    for kind, fig in _figures(items).items():
        assert fig.get_layout_engine() is None, kind  # placed once, no layout pass per draw
        r = _drawn(fig)
        box = fig.bbox
        for ax in fig.axes:
            tight = ax.get_tightbbox(r, bbox_extra_artists=[])
            assert _inside(tight, box), (kind, ax.get_title(), tight, box)
        for leg in fig.legends:
            lb = leg.get_window_extent(r)
            assert _inside(lb, box), (kind, lb, box)
            for ax in fig.axes:  # below the axes, never over the data
                assert not _overlap(lb, ax.get_tightbbox(r, bbox_extra_artists=[])), kind


def test_every_figure_made_here_is_laid_out(toy):
    """Figures outside the default set too: no legend, a single SDpp, the poster's figure, a wide page."""
    import pandas as pd

    pt = toy["pt"]
    table = pd.DataFrame({"N": [1, 10, 100], "closed_form": [1.0, 0.1, 0.01], "traditional": [2.0, 0.05, 0.02], "proxy": [0.9, 0.12, 0.011]})
    figs = [plots.plot_ese(pt, legend=False, title="no legend"), plots.plot_ese([pt, toy["mcmc"]], width="double"),
            plots.plot_sdpp(pt), plots.plot_sdpp(pt, colorbar=False), plots.plot_error_expectation(table, title="poster"),
            plots.plot_mse(pt, width=5.0), plots.plot_convergence(pt, budget="samples")]
    for fig in figs:
        r = _drawn(fig)
        for ax in fig.axes:
            assert _inside(ax.get_tightbbox(r, bbox_extra_artists=[]), fig.bbox), ax.get_title()
        pos = fig.axes[0].get_position()  # the data, not the margins, fill the page
        assert pos.width > 0.5 and pos.height > 0.4, fig.axes[0].get_title()
    assert not figs[0].legends and len(figs[3].axes) == 1


@pytest.mark.parametrize("kind", ["sdpp", "errors", "spectrum"])
def test_image_panels_and_colour_bar_do_not_overlap(toy, kind):
    fig = plots.make_figure(kind, [toy["pt"], toy["mcmc"]])
    r = _drawn(fig)
    boxes = [ax.get_tightbbox(r, bbox_extra_artists=[]) for ax in fig.axes]
    assert len(boxes) == {"sdpp": 3, "errors": 7, "spectrum": 3}[kind]  # panels + one colour bar
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not _overlap(a, b), kind
    for ax in fig.axes[:-1]:  # each image fills its panel at the data's aspect (nothing squeezed)
        im = ax.get_images()[0]
        left, right, bottom, top = im.get_extent()
        h, w = abs(top - bottom), abs(right - left)
        pos = ax.get_position(original=False)
        fw, fh = fig.get_size_inches()
        assert pos.height * fh / (pos.width * fw) == pytest.approx(h / w, rel=0.02)


def test_no_mathtext_in_any_label(toy):
    """Mathtext parsing took a fifth of a log-axis figure: every label is plain text, the log ticks Unicode powers."""
    for kind, fig in _figures([toy["pt"]]).items():
        _drawn(fig)
        texts = [t for ax in fig.axes for t in (ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts)]
        texts += [tick.label1 for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
                  for tick in axis.get_major_ticks() + axis.get_minor_ticks()]
        texts += [t for leg in fig.legends for t in (*leg.get_texts(), leg.get_title())]
        bad = [t.get_text() for t in texts if t.get_visible() and t.get_text().count("$") >= 2]
        assert not bad, (kind, bad)
    ax = plots.make_figure("convergence", [toy["pt"]]).axes[0]
    ax.figure.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    powers = set("⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
    # Unicode powers (10⁻³, 2×10⁻³) or, where every tick lies in [0.01, 1000), decimals
    assert labels and all(("10" in s and set(s[s.rindex("10") + 2:]) <= powers) or float(s) > 0 for s in labels), labels


@pytest.mark.parametrize(("tex", "plain"), [
    (r"$\mathdefault{10^{-3}}$", "10⁻³"),
    (r"$\mathdefault{10^{12}}$", "10¹²"),
    (r"$\mathdefault{2\times10^{-3}}$", "2×10⁻³"),
    (r"$\mathdefault{-10^{2}}$", "−10²"),
    (r"$\mathdefault{1}$", "1"),
    ("", ""),
    ("0.25", "0.25"),
])
def test_plain_math(tex, plain):
    assert plain_math(tex) == plain


def _label_value(text: str) -> float:
    """A plain tick label (``2×10⁻²``, ``10³``, ``0.0028``) read back as a number."""
    sup = str.maketrans("\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079\u207b", "0123456789-")
    t = text.replace("\u2212", "-")
    if "10" not in t or "\u00d7" not in t and not any(c in t for c in "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079\u207b"):
        return float(t)
    mant, _, power = t.rpartition("10")
    return float(mant.rstrip("\u00d7") or 1.0) * 10.0 ** int(power.translate(sup))


@pytest.mark.parametrize("lims", [(1.0, 1000.0), (2.7e-3, 2.9e-3), (1e-12, 3e-5), (0.5, 40.0), (0.08, 0.3), (7e-3, 0.12), (1e-4, 0.2)])
def test_log_ticks_inside_the_view_and_enough_labels(lims):
    """Ticks only inside the view; at least two labelled ticks at any span (0.08-0.3 had none above 0.1); labels say their value."""
    from matplotlib.figure import Figure

    ours, stock = Figure().add_subplot(), Figure().add_subplot()
    for ax in (ours, stock):
        ax.set_yscale("log")
        ax.set_ylim(*lims)
    log_axis(ours.yaxis)
    lo, hi = lims
    minor, major = ours.yaxis.get_ticklocs(minor=True), ours.yaxis.get_ticklocs()
    for locs in (minor, major):
        assert np.all((locs >= lo * (1 - 1e-9)) & (locs <= hi * (1 + 1e-9)))
    ours.figure.canvas.draw()
    labels = {t.get_position()[1]: t.get_text() for t in ours.yaxis.get_ticklabels() if t.get_text()}
    assert len(labels) >= 2, labels
    assert len(labels) <= 12  # not crowded
    for y, text in labels.items():
        assert "$" not in text and _label_value(text) == pytest.approx(y, rel=1e-6), text
    assert not any(t.get_text() for t in ours.yaxis.get_ticklabels(minor=True))
    if np.log10(hi / lo) >= 2.5:  # wide spans keep matplotlib's decade ticks
        stock_major = np.asarray(stock.yaxis.get_ticklocs())
        np.testing.assert_allclose(major, stock_major[(stock_major >= lo * (1 - 1e-9)) & (stock_major <= hi * (1 + 1e-9))])


def test_zero_error_figures_keep_their_note_inside(zero, tmp_path):
    paths = plots.save_analysis_plots(zero, tmp_path)
    assert {p.stem for p in paths} == set(plots.ANALYSIS_PLOTS) - {"errors"} | ({"errors"} if zero.examples else set())
    for kind in ("ese", "mse", "spectrum"):
        fig = plots.make_figure(kind, [zero])
        r = _drawn(fig)
        notes = [t for t in fig.axes[0].texts if t.get_text() == plots.ZERO_NOTE]
        assert len(notes) == 1, kind
        assert _inside(notes[0].get_window_extent(r), fig.bbox), kind


def test_saved_pngs_are_rgb_at_the_figure_size(toy, tmp_path):
    from PIL import Image

    pt = toy["pt"]
    paths = plots.save_analysis_plots(pt, tmp_path)
    assert sorted(p.stem for p in paths) == sorted(plots.ANALYSIS_PLOTS)
    for p in paths:
        with Image.open(p) as im:
            im.load()
            assert im.mode == "RGB" and im.info.get("Software") == "ese-toolkit", p.name
            fig = plots.make_figure(p.stem, [pt])
            w, h = fig.get_size_inches() * plots.DEFAULT_DPI
            assert im.size == (int(w), int(h)), p.name  # the figure's size at the default dpi
            assert np.asarray(im).std() > 5, p.name  # something drawn, not a blank page
    wide = {"errors": 7.0, "ese": 3.4, "mse": 3.4, "bias": 3.4, "thumbnails": 3.4}
    for stem, inches in wide.items():
        with Image.open(tmp_path / f"{stem}.png") as im:
            assert im.size[0] == round(inches * plots.DEFAULT_DPI), stem


def test_png_bytes_equal_matplotlibs_own_png(toy):
    """The direct Agg path draws the same pixels as ``savefig``; transparent figures keep their alpha."""
    import matplotlib.image as mpimg

    fig = plots.make_figure("mse", [toy["pt"]])
    ours = mpimg.imread(io.BytesIO(plots.figure_bytes(fig, "png", dpi=80)))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    theirs = mpimg.imread(io.BytesIO(buf.getvalue()))
    assert ours.shape[:2] == theirs.shape[:2] and ours.shape[2] == 3
    np.testing.assert_allclose(ours, theirs[..., :3], atol=1 / 255)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    class GuiCanvas(FigureCanvasAgg):  # as TkAgg or QtAgg: drawn through savefig, the window left alone
        def draw(self):
            raise AssertionError("drew on the window's canvas")

    gui = plots.make_figure("ese", [toy["pt"]])
    GuiCanvas(gui)
    assert mpimg.imread(io.BytesIO(plots.figure_bytes(gui, "png", dpi=30))).shape[1] == round(3.4 * 30)
    fig.set_facecolor((1, 1, 1, 0))
    clear = mpimg.imread(io.BytesIO(plots.figure_bytes(fig, "png", dpi=40)))
    assert clear.shape[2] == 4 and clear[..., 3].min() < 1
    for fmt, magic in (("pdf", b"%PDF"), ("svg", b"<?xml")):
        assert plots.figure_bytes(fig, fmt).startswith(magic)
    with pytest.raises(ValueError, match="format"):
        plots.figure_bytes(fig, "jpg")


def test_report_embeds_saved_figures_without_drawing_again(toy, tmp_path, monkeypatch):
    from ese_toolkit.report import write_report

    pt = toy["pt"]
    plots.save_analysis_plots(pt, tmp_path)

    def no_drawing(*args, **kwargs):
        raise AssertionError("the report drew a figure it had in assets")

    monkeypatch.setattr(plots, "make_figure", no_drawing)
    text = write_report([pt], tmp_path / "report.html", assets=tmp_path).read_text()
    import base64

    for k in plots.ANALYSIS_PLOTS:
        assert base64.b64encode((tmp_path / f"{k}.png").read_bytes()).decode() in text, k


def test_the_collector_is_left_as_found(toy, tmp_path):
    """Drawing freezes the older objects (gc.freeze) and unfreezes them; a caller's own freeze is kept."""
    import gc

    assert gc.get_freeze_count() == 0
    plots.save_analysis_plots(toy["pt"], tmp_path / "a", kinds=("mse", "ese"))
    assert gc.get_freeze_count() == 0 and gc.isenabled()
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        plots.save_analysis_plots(toy["pt"], tmp_path / "b", kinds=("mse",))
        assert gc.get_freeze_count() > frozen // 2  # still frozen (a few frozen objects may have been freed)
    finally:
        gc.unfreeze()
