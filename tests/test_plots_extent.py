"""Every figure with 60-character names and three analyses: every drawn text inside the figure, no two titles overlapping.

Also the figure fixes of issue 19 that are numbers: the convergence label of
Cycles-style set names, the fixed p-map scale, the bias panel's bars, the
thumbnails' rebuilt reference.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ese_toolkit import analyze, plots
from ese_toolkit.plots.layout import ELLIPSIS

NAMES = [
    "Blender Cycles (path tracing, 4 spp, seed set 1) default scene",
    "Blender Cycles (path tracing, 4 spp, seed set 2) clamp direct 10",
    "LuxCoreRender (bidirectional path tracing, 4 spp, tiles 32 x 32)",
]
NAMES = [n[:60] for n in NAMES]


@pytest.fixture(scope="module")
def three():
    """Three analyses (16 x 20, 12 renders) with 60-character names: unbiased, biased by +0.05, noisier."""
    assert all(len(n) == 60 for n in NAMES)
    rng = np.random.default_rng(0)
    ref = rng.uniform(0.2, 1.0, (16, 20))
    return [analyze([ref + b + rng.normal(0, s, ref.shape) for _ in range(12)], ref, name=n, workers=1, warn=False)
            for n, b, s in zip(NAMES, (0.0, 0.05, 0.0), (0.1, 0.1, 0.3))]


@pytest.fixture(scope="module")
def studies():
    from ese_toolkit.rates import convergence
    from ese_toolkit.render.toy import reference, render

    out = []
    for j, alg in enumerate(("is", "pt-clamp", "pt")):
        sets = [[render(alg, width=8, height=8, spp=s, seed=10_000 * s + k + 100 * j) for k in range(10)] for s in (1, 4, 16)]
        out.append(convergence(sets, reference=reference(8, 8), budgets=[1, 4, 16], n_boot=100, workers=1, label=NAMES[j]))
    return out


def _drawn_texts(fig):
    """``(renderer, texts)``: every text artist matplotlib draws (tick labels of ticks outside the view are not drawn)."""
    import matplotlib.text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    hidden = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            tol = 1e-9 * max(abs(lo), abs(hi), 1e-300)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - tol <= tick.get_loc() <= hi + tol:
                    hidden.update((id(tick.label1), id(tick.label2)))
    texts = [t for t in fig.findobj(matplotlib.text.Text)
             if id(t) not in hidden and t.get_visible() and t.get_text().strip() and (t.axes is None or t.axes.get_visible())]
    return renderer, texts


def assert_fits(fig, what):
    renderer, texts = _drawn_texts(fig)
    w, h = fig.bbox.width, fig.bbox.height
    assert texts, what
    for t in texts:
        e = t.get_window_extent(renderer)
        assert e.x0 >= -0.5 and e.y0 >= -0.5 and e.x1 <= w + 0.5 and e.y1 <= h + 0.5, (what, t.get_text(), e.bounds, (w, h))
    titles = [t for ax in fig.axes for t in (ax.title, ax._left_title, ax._right_title) if t.get_text().strip()]
    titles += [t for t in ([fig._suptitle] if fig._suptitle is not None else [])]
    for a, b in itertools.combinations(titles, 2):
        assert not a.get_window_extent(renderer).overlaps(b.get_window_extent(renderer)), (what, a.get_text(), b.get_text())
    return texts


@pytest.mark.parametrize("kind", list(plots.PLOT_KINDS))
def test_every_kind_fits_with_long_names_and_three_analyses(three, kind):
    fig = plots.make_figure(kind, three)
    texts = assert_fits(fig, kind)
    legend_text = " ".join(t.get_text().replace("\n", " ") for leg in fig.legends for t in leg.get_texts())
    for name in NAMES:  # whole in a legend (wrapped, never cut), or shortened with an ellipsis in a title
        whole = name in legend_text
        short = any(ELLIPSIS in t.get_text() for t in texts)
        assert whole or short, (kind, name)


@pytest.mark.parametrize("kind", list(plots.PLOT_KINDS))
def test_every_kind_fits_with_one_long_name(three, kind):
    assert_fits(plots.make_figure(kind, three[:1]), kind)


def test_convergence_figures_fit_and_keep_names_whole(studies):
    from ese_toolkit.rates.plots import plot_band_rates, plot_convergence_study, plot_rates, plot_self_convergence

    for draw in (plot_convergence_study, plot_rates, plot_band_rates, plot_self_convergence):
        fig = draw(studies)
        assert_fits(fig, draw.__name__)
        legend = " ".join(t.get_text().replace("\n", " ") for leg in fig.legends for t in leg.get_texts())
        assert all(n in legend for n in NAMES), draw.__name__
    fig = plot_self_convergence(studies)
    fig.canvas.draw()
    ax = fig.axes[0]
    labelled = [t for t in ax.get_yticklabels() if t.get_text() and ax.get_ylim()[0] <= t.get_position()[1] <= ax.get_ylim()[1]]
    assert len(labelled) >= 2  # the panel had a single y tick


def test_check_figure_fits_and_has_the_fixed_scale():
    from ese_toolkit.gates import check
    from ese_toolkit.gates.plots import check_figure, p_map_scale

    rng = np.random.default_rng(2)
    ref = rng.uniform(0.5, 1, (24, 24))
    renders = [ref + rng.normal(0, 0.1, ref.shape) for _ in range(16)]
    res = check(renders, ref, workers=1)
    fig = check_figure(res)
    assert_fits(fig, "check")
    top, alpha_line, level = p_map_scale(res)
    lv = next(x for x in res.levels if x.tile == res.tile)
    assert level == pytest.approx(lv.alpha / lv.n_tested) and top == pytest.approx(-math.log10(level))
    assert alpha_line == pytest.approx(-math.log10(res.alpha))
    im = fig.axes[1].get_images()[0]
    assert im.norm.vmin == 0.0 and im.norm.vmax == pytest.approx(top)  # fixed, not autoscaled
    assert -math.log10(0.19) / top < 0.25  # p = 0.19 is dark, not the brightest colour
    assert any(t.get_text() == f"\u03b1 {res.alpha:g}" for t in fig.axes[2].get_yticklabels())


def test_compare_figure_fits():
    from ese_toolkit.gates import compare
    from ese_toolkit.gates.plots import compare_figure

    rng = np.random.default_rng(0)
    ref = rng.uniform(0.5, 1, (16, 16))
    base = [ref + rng.normal(0, 0.1, ref.shape) for _ in range(12)]
    cand = [ref + rng.normal(0, 0.12, ref.shape) for _ in range(12)]
    assert_fits(compare_figure(compare(base, cand, reference=ref, workers=1)), "compare")


def test_convergence_label_of_cycles_style_sets():
    from ese_toolkit.rates.result import common_label, tidy_label

    names = ["Blender Cycles (path tracing, 4 spp, seed set 2)", "Blender Cycles (path tracing, 16 spp, seed set 2)"]
    assert common_label(names) == "Blender Cycles"
    assert common_label(["Blender Cycles (1 spp)", "Blender Cycles (4 spp)"]) == "Blender Cycles"
    assert common_label(["runs_spp1", "runs_spp4", "runs_spp16"]) == "runs"
    assert common_label(["pt_4spp", "pt_16spp"]) == "pt"
    assert tidy_label("Blender Cycles (") == "Blender Cycles"  # what convergence.json held before


def test_bias_panel_bars_are_the_split(three):
    fig = plots.plot_bias(three)
    bars = fig.axes[-1]
    for a in three:
        b2, var = a.bias_variance
        e = a.expected_mse.value
        dark = [p for p in bars.patches if p.get_gid() == f"bias2:{a.name}"][0]
        light = [p for p in bars.patches if p.get_gid() == f"variance:{a.name}"][0]
        assert dark.get_width() == pytest.approx(max(b2.value, 0) / e) and dark.get_width() + light.get_width() == pytest.approx(1.0)
        img = [im for ax in fig.axes for im in ax.get_images() if im.get_gid() == f"mean-error:{a.name}"][0]
        np.testing.assert_allclose(np.asarray(img.get_array()), a.mean_error_image.reshape(a.height, a.width))
    biased = [p for p in bars.patches if p.get_gid() == f"bias2:{NAMES[1]}"][0]
    assert biased.get_width() > 0.1  # +0.05 on sigma 0.1: bias2 0.0025 of E[MSE] 0.0125


def test_thumbnails_rebuild_the_reference_of_arrays(three):
    from ese_toolkit.plots.bias import reference_image

    rng = np.random.default_rng(0)
    ref = rng.uniform(0.2, 1.0, (16, 20))
    img, what = reference_image(three[0])
    np.testing.assert_allclose(img, ref, atol=1e-12)
    assert "rebuilt" in what
    fig = plots.plot_thumbnails(three)
    assert len([ax for ax in fig.axes if ax.get_images()]) == 1 + len(three)  # one shared reference, one mean each
