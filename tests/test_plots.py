"""The figures show the analysis' numbers: plotted data is compared with the Analysis fields."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from ese_toolkit import plots
from ese_toolkit.analysis import analyze
from ese_toolkit.errors import InputError
from ese_toolkit.plots.prediction import prediction_refused
from ese_toolkit.render.toy import render_folder


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """pt and mcmc on the toy scene: 16 renders of 32 x 24 with times and spp (time-normalised)."""
    root = tmp_path_factory.mktemp("toy")
    out = {}
    for algo in ("pt", "mcmc"):
        d = render_folder(root / algo, algorithm=algo, runs=16, spp=2, width=32, height=24, seed=3, workers=1, progress=False)
        out[algo] = analyze(d, name=algo, workers=1)
    return out


@pytest.fixture(scope="module")
def plain():
    """White noise arrays (no times), once per convention."""
    rng = np.random.default_rng(7)
    renders = [rng.normal(1.0, 0.2, (20, 20)) for _ in range(12)]
    return {c: analyze(renders, np.ones((20, 20)), convention=c, name=f"noise-{c}", workers=1) for c in ("normalized", "paper")}


def _by_gid(fig, gid):
    found = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid]
    assert len(found) == 1, gid
    return found[0]


def _find(fig, gid):
    """The one artist with this gid, or None."""
    found = fig.findobj(lambda a: a.get_gid() == gid)
    assert len(found) <= 1, gid
    return found[0] if found else None


def _images(fig):
    return [im for ax in fig.axes for im in ax.get_images()]


def test_ese_mean_lines_and_band_fills_are_the_analysis_bands(toy):
    pt, mcmc = toy["pt"], toy["mcmc"]
    fig = plots.plot_ese([pt, mcmc])
    ax = fig.axes[0]
    assert ax.get_yscale() == "log" and ax.get_xscale() == "linear"
    for a in (pt, mcmc):
        line = _by_gid(fig, f"mean:{a.name}")
        np.testing.assert_array_equal(line.get_xdata(), a.frequencies)
        np.testing.assert_allclose(line.get_ydata(), a.band("mean"))
        assert line.get_linewidth() >= 2 and line.get_label() == a.caption
    fills = ax.collections
    assert len(fills) == 6  # three band pairs per analysis
    ys = fills[0].get_paths()[0].vertices[:, 1]
    for label in ("0-10", "90-100"):  # the outer pair of pt, the first drawn
        assert np.all(np.isin(pt.band(label), ys)), label
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == [pt.caption, mcmc.caption]
    assert any(t.get_text() == "N=16" for t in ax.texts)


def test_ese_draws_into_a_given_axes_and_refuses_mixed_conventions(toy, plain):
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    assert plots.plot_ese(toy["pt"], ax=ax, title="t") is fig
    assert ax.get_title() == "t" and ax.get_legend() is not None
    with pytest.raises(InputError, match="convention"):
        plots.plot_ese([plain["normalized"], plain["paper"]])


def test_sdpp_image_and_fixed_or_shared_scale(toy):
    pt, mcmc = toy["pt"], toy["mcmc"]
    fig = plots.plot_sdpp(pt, vmax=0.05)
    (im,) = _images(fig)
    np.testing.assert_array_equal(im.get_array(), pt.sdpp_image[:, :, 0])
    assert im.get_clim() == (0.0, 0.05) and len(fig.axes) == 2  # image + colour bar
    grid = plots.plot_sdpp_grid([pt, mcmc])
    ims = _images(grid)
    expect = max(np.quantile(a.sdpp_image[:, :, 0], 0.995) for a in (pt, mcmc))
    assert ims[0].get_clim() == ims[1].get_clim() == (0.0, pytest.approx(expect))
    np.testing.assert_array_equal(ims[1].get_array(), mcmc.sdpp_image[:, :, 0])
    assert plots.plot_sdpp_grid([pt, mcmc], vmax=0.2).axes[0].get_images()[0].get_clim() == (0.0, 0.2)
    with pytest.raises(InputError, match="vmax"):
        plots.plot_sdpp(pt, vmax=-1)


def test_error_images_symmetric_scale(toy):
    pt = toy["pt"]
    fig = plots.plot_errors(pt)
    ims = _images(fig)
    assert len(ims) == 3
    for im, key in zip(ims, ("lowest", "median", "highest")):
        np.testing.assert_array_equal(im.get_array(), np.squeeze(pt.examples[key]))
        lo, hi = im.get_clim()
        assert lo == -hi and hi > 0
    order = np.argsort(pt.mse, kind="stable")
    assert pt.files[order[-1]] in fig.axes[2].get_title()
    assert len(_images(plots.plot_errors([pt, toy["mcmc"]]))) == 6


def test_spectrum_is_centred_power(plain):
    for conv, a in plain.items():
        fig = plots.plot_spectrum(a)
        (im,) = _images(fig)
        want = a.power_image if conv == "paper" else np.fft.fftshift(a.power_image)
        np.testing.assert_allclose(np.ma.filled(im.get_array(), np.nan), np.where(want > 0, want, np.nan))
        left, right, bottom, top = im.get_extent()
        assert left == pytest.approx(-0.5 - 0.5 / want.shape[1]) and top == pytest.approx(0.5 - 0.5 / want.shape[0])
        assert im.norm.__class__.__name__ == "LogNorm"


def test_sorted_mse_with_expected_value(toy):
    pt, mcmc = toy["pt"], toy["mcmc"]
    fig = plots.plot_mse([pt, mcmc])
    for a in (pt, mcmc):
        np.testing.assert_allclose(_by_gid(fig, f"mse:{a.name}").get_ydata(), np.sort(a.mse))
        ydata = _by_gid(fig, f"expected:{a.name}").get_ydata()
        assert ydata[0] == pytest.approx(a.expected_mse.value) == pytest.approx(a.mse.mean())


def test_convergence_is_the_proxy_prediction_in_plain_mse(toy, plain):
    pt, mcmc = toy["pt"], toy["mcmc"]
    fig = plots.plot_convergence([pt, mcmc], budget="seconds", k_max=100)
    ax = fig.axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log"
    drawn = 0
    for a in (pt, mcmc):
        dot = _find(fig, f"dot:{a.name}")
        assert dot is not None
        if prediction_refused(a) is not None:
            assert _find(fig, f"convergence:{a.name}") is None
            continue
        drawn += 1
        line = _by_gid(fig, f"convergence:{a.name}")
        x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        t = a.mean_time_s
        assert x[0] == pytest.approx(t)
        raw = a.mse.mean()  # plain MSE of one short render (raw in a time-normalised analysis too)
        np.testing.assert_allclose(y, raw * t / x)  # E / k at budget k t
        np.testing.assert_allclose(y, [p.value for p in a.proxy_prediction(x / t)])
    assert drawn >= 1  # the unbiased path tracer has its line
    one = plots.plot_convergence(pt, budget="samples")  # one analysis: its dot and a note, no slope -1 line through it
    assert _find(one, "convergence:pt") is None and _find(one, "single-note") is not None
    assert _find(one, "dot:pt") is not None
    a = plain["normalized"]
    with pytest.raises(InputError, match="time"):
        plots.plot_convergence(a, budget="seconds")
    with pytest.raises(InputError, match="budget"):
        plots.plot_convergence(a, budget="weeks")


def test_convergence_lines_only_where_they_mean_something():
    """No 1/k line for a biased set (bias^2 interval above 0) nor for identical renders; an unbiased set beside them keeps its line."""
    rng = np.random.default_rng(4)
    ref = rng.uniform(0.2, 1.0, (16, 16))
    fair = analyze([ref + rng.normal(0, 0.2, ref.shape) for _ in range(16)], ref, name="fair", workers=1, warn=False)
    biased = analyze([ref + 0.1 + rng.normal(0, 0.2, ref.shape) for _ in range(16)], ref, name="biased", workers=1, warn=False)
    same = ref + rng.normal(0, 0.2, ref.shape)
    copies = analyze([same.copy() for _ in range(16)], ref, name="copies", workers=1, warn=False)
    assert prediction_refused(fair) is None
    assert "biased" in prediction_refused(biased) and "vary" in prediction_refused(copies)
    fig = plots.plot_convergence([fair, biased, copies])
    assert _find(fig, "convergence:fair") is not None
    assert _find(fig, "convergence:biased") is None and _find(fig, "convergence:copies") is None
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(t.startswith("biased (no line: biased") for t in texts) and any("copies (no line" in t for t in texts)


def test_error_expectation_curves():
    df = pd.DataFrame({"N": [1, 10, 100], "closed_form": [9.9, 0.99, 0.099], "traditional": [3.0, 2.0, 0.01], "proxy": [9.0, 1.1, 0.1]})
    fig = plots.plot_error_expectation(df)
    for col in ("closed_form", "traditional", "proxy"):
        np.testing.assert_allclose(_by_gid(fig, col).get_ydata(), df[col])
    with pytest.raises(InputError, match="proxy"):
        plots.plot_error_expectation(df.drop(columns="proxy"))


@pytest.mark.parametrize("fmt, magic", [("pdf", b"%PDF"), ("svg", b"<?xml"), ("png", b"\x89PNG")])
def test_save_figure_formats_and_sizes(toy, tmp_path, fmt, magic):
    fig = plots.plot_ese([toy["pt"], toy["mcmc"]], width="column")
    p = plots.save_figure(fig, tmp_path / f"ese.{fmt}", dpi=100)
    data = p.read_bytes()
    assert data.startswith(magic) and len(data) > 2000
    if fmt == "png":
        import matplotlib.image as mpimg

        assert mpimg.imread(p).shape[1] == 340  # 3.4 in at 100 dpi
    if fmt == "svg":
        assert b"<svg" in data and b'href="http' not in data  # no external references


def test_save_analysis_plots_and_bad_arguments(toy, plain, tmp_path):
    paths = plots.save_analysis_plots(toy["pt"], tmp_path / "a", dpi=60)
    assert sorted(p.name for p in paths) == sorted(f"{k}.png" for k in plots.ANALYSIS_PLOTS)
    two = plots.save_analysis_plots(toy["pt"], tmp_path / "c", formats=("pdf", ".svg"), kinds=("mse",))
    assert [p.name for p in two] == ["mse.pdf", "mse.svg"]
    assert all(p.stat().st_size > 1000 for p in paths)
    a = plain["normalized"]
    a_noex = type(a)(**{**a.__dict__, "examples": {}})
    names = {p.name for p in plots.save_analysis_plots(a_noex, tmp_path / "b", dpi=60, kinds=("ese", "errors"))}
    assert "errors.png" not in names and "ese.png" in names
    with pytest.raises(InputError, match="error image"):
        plots.plot_errors(a_noex)
    with pytest.raises(InputError, match="suffix|must end"):
        plots.save_figure(plots.plot_mse(a), tmp_path / "x.jpg")
    with pytest.raises(InputError, match="width"):
        plots.plot_ese(a, width="wide")
    with pytest.raises(InputError, match="kind"):
        plots.make_figure("pie", a)
    with pytest.raises(InputError, match="Analysis"):
        plots.plot_ese([np.zeros(3)])


def test_units_are_drawn_per_quantity_and_raw_and_time_normalised_never_share_an_axis(toy, plain):
    """Issue 21: the MSE axes are raw MSE; spectra and SDpp of a time-normalised analysis say x s / x sqrt(s);
    raw and time-normalised spectra or SDpp are refused on one axis or colour scale (the MSE plot takes both)."""
    pt = toy["pt"]
    raw = analyze(pt.options["input_dir"], name="pt-raw", workers=1, time_normalize=False, examples=False)
    assert pt.options["time_normalized"] and not raw.options["time_normalized"]
    fig = plots.plot_mse([pt, raw])
    assert fig.axes[0].get_ylabel() == "MSE (raw)"
    np.testing.assert_allclose(_by_gid(fig, "mse:pt").get_ydata(), _by_gid(fig, "mse:pt-raw").get_ydata(), rtol=1e-12)
    assert "\u00d7 s" in plots.plot_ese(pt).axes[0].get_ylabel() and "\u00d7 s" not in plots.plot_ese(raw).axes[0].get_ylabel()
    assert plots.plot_convergence([pt, raw]).axes[0].get_ylabel() == "predicted expected MSE (raw)"
    labels = [ax.get_ylabel() for ax in plots.plot_sdpp_grid(pt).axes] + [ax.get_ylabel() for ax in plots.plot_sdpp(pt).axes]
    assert any("\u00d7\u221as" in lb for lb in labels)
    assert not any("\u221as" in ax.get_ylabel() for ax in plots.plot_sdpp_grid(raw).axes)
    for draw in (plots.plot_ese, plots.plot_sdpp_grid, plots.plot_spectrum):
        with pytest.raises(InputError, match="time normalisation differs"):
            draw([pt, raw])
    with pytest.raises(InputError, match="time normalisation differs"):
        plots.plot_errors([pt, dataclasses.replace(raw, examples=pt.examples)])
