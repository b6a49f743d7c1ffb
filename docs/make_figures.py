"""Regenerate the README figures with the toolkit itself.

Run from the repository root::

    python docs/make_figures.py              # all three, about a minute on 2 cores
    python docs/make_figures.py --only toy   # one of: toy, expectation, cbox, luxcore, convergence

Writes (PNG, 4.6 in wide at 160 dpi, well under 150 KB each):

- ``docs/figures/toy_ese.png``: the Error Spectrum Ensembles of the toy
  integrator's ``pt`` (Monte Carlo) and ``mcmc`` (PSSMLT), 128 x 128, 128 runs
  at 4 spp each, time-normalised: flat against rising at low frequencies;
- ``docs/figures/error_expectation.png``: the poster's toy integration, N up to
  1e7 (closed form, one run's MSE, the proxy's estimate);
- ``docs/figures/cbox_path_vs_ptracer.png``: Mitsuba 3's path tracer against
  its particle tracer on the Cornell box, from the committed fixtures
  ``fixtures/cbox_path`` and ``fixtures/cbox_ptracer``: the ensembles and the
  SDpp images on a shared scale;
- ``docs/figures/luxcore_paper.png``: the poster's four algorithms on LuxCore (PT, BDPT, PSSMLT,
  BDPT + PSSMLT), from the committed ``fixtures/luxcore_paper`` (``notebooks/paper_luxcore.ipynb``);
- ``docs/figures/convergence.png``: ``ese convergence`` on Mitsuba's path
  tracer (the committed ``fixtures/cbox_path_spp1..64``), the toy ``mcmc``
  and the toy ``pt-clamp`` (64 x 64, 64 runs at 1, 4, 16, 64 spp): E[MSE]
  against spp with the fitted rates, the rate per frequency band, and the
  self-convergence of the largest set;
- ``docs/figures/report_screenshot.png``: ``report.html`` of three toy sets
  (``pt``, ``pt-clamp``, ``is``; 32 runs of 64 x 48 at 4 spp) named as
  Blender names its renders (``Blender Cycles (path tracing, 4 spp, seed set
  2, clamp 10)``), screenshot by headless Chromium (a 1200 px window at
  scale 0.8; needs ``chromium``), 256 colours (median cut plus the figures' line colours), from the top down to the SDpp
  figure.

Render times enter the captions (``t: SPPxSECs``), so the figures differ
slightly from machine to machine; everything else is seeded.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

WIDTH_IN = 4.6
DPI = 160


def toy(out: Path) -> Path:
    from ese_toolkit.analysis import analyze
    from ese_toolkit.plots import plot_ese, save_figure
    from ese_toolkit.render.toy import render_folder

    with tempfile.TemporaryDirectory(prefix="ese-toy-") as tmp:
        res = []
        for algo in ("pt", "mcmc"):
            d = render_folder(Path(tmp) / algo, algorithm=algo, runs=128, spp=4, width=128, height=128, seed=0, progress=False)
            res.append(analyze(d, name=algo))
    fig = plot_ese(res, width=WIDTH_IN, title="toy integrator, 128x128: pt (MC) vs mcmc (PSSMLT)")
    return save_figure(fig, out / "toy_ese.png", dpi=DPI)


def expectation(out: Path) -> Path:
    from ese_toolkit.experiments import error_expectation
    from ese_toolkit.plots import plot_error_expectation, save_figure

    table = error_expectation(n_max=10**7, per_decade=20, pixels=5, seed=0)
    fig = plot_error_expectation(table, width=WIDTH_IN, title="error expectation: f(x) = 1/(x + 1e-4), 5 pixels")
    return save_figure(fig, out / "error_expectation.png", dpi=DPI)


def cbox(out: Path) -> Path:
    import matplotlib
    import numpy as np
    from matplotlib.figure import Figure

    from ese_toolkit.analysis import analyze
    from ese_toolkit.plots import plot_ese, plot_sdpp, save_figure
    from ese_toolkit.plots.style import STYLE

    res = [analyze(ROOT / "fixtures" / f"cbox_{k}", name=k) for k in ("path", "ptracer")]
    vmax = max(float(np.quantile(a.sdpp_image, 0.995)) for a in res)  # one SDpp scale
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(WIDTH_IN * 1.5, WIDTH_IN * 0.62), layout="constrained")
        left, right = fig.subfigures(1, 2, width_ratios=[1.9, 1])
        plot_ese(res, ax=left.add_subplot(), title="Mitsuba 3 Cornell box, 48x48, 32 runs at 1 spp")
        axes = right.subplots(2, 1)
        for ax, a in zip(axes, res):
            plot_sdpp(a, ax=ax, vmax=vmax)
    return save_figure(fig, out / "cbox_path_vs_ptracer.png", dpi=DPI)


def luxcore(out: Path) -> Path:
    import matplotlib
    from matplotlib.figure import Figure

    from ese_toolkit.analysis import analyze
    from ese_toolkit.plots import plot_ese, save_figure
    from ese_toolkit.plots.style import STYLE

    root = ROOT / "fixtures" / "luxcore_paper"
    names = {"pt": "PT", "bdpt": "BDPT", "pssmlt": "PSSMLT", "bdpt_pssmlt": "BDPT+PSSMLT"}
    res = [analyze(root / k / "renders", reference=root / ("reference_bdpt.exr" if k.startswith("bdpt") else "reference.exr"),
                   name=v, workers=1) for k, v in names.items()]
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(WIDTH_IN * 1.5, WIDTH_IN * 0.62), layout="constrained")
        plot_ese(res, ax=fig.add_subplot(), title="LuxCore 2.11, 64x48, 64 runs each at about equal time")
    return save_figure(fig, out / "luxcore_paper.png", dpi=DPI)


def convergence(out: Path) -> Path:
    from ese_toolkit.rates import convergence as measure
    from ese_toolkit.rates.plots import plot_convergence_study
    from ese_toolkit.plots import save_figure
    from ese_toolkit.render.toy import reference, render

    spps = (1, 4, 16, 64)
    res = [measure([ROOT / "fixtures" / f"cbox_path_spp{k}" for k in spps], label="Mitsuba path (Cornell box)")]
    ref = reference(64, 64)
    for algo in ("mcmc", "pt-clamp"):
        sets = [[render(algo, width=64, height=64, spp=s, seed=1_000_000 * s + k) for k in range(64)] for s in spps]
        res.append(measure(sets, reference=ref, budget="spp", budgets=list(spps), label=f"toy {algo}"))
    fig = plot_convergence_study(res, width=WIDTH_IN * 2.2)
    return save_figure(fig, out / "convergence.png", dpi=DPI)


#: The three analyses of the report screenshot: Blender's default names are this long.
REPORT_NAMES = {
    "pt": "Blender Cycles (path tracing, 4 spp, seed set 1)",
    "pt-clamp": "Blender Cycles (path tracing, 4 spp, seed set 2, clamp 10)",
    "is": "Blender Cycles (path tracing, light tree, 4 spp, seed set 3)",
}


def report_screenshot(out: Path) -> Path:
    """``report.html`` of three toy sets with Cycles-style names, screenshot by headless Chromium, quantised to 128 colours."""
    import shutil
    import subprocess

    from PIL import Image

    from ese_toolkit.analysis import analyze
    from ese_toolkit.render.toy import render_folder
    from ese_toolkit.report import write_report

    exe = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
    if exe is None:
        raise SystemExit("the report screenshot needs headless chromium (apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="ese-report-") as tmp:
        res = []
        for algo, name in REPORT_NAMES.items():
            d = render_folder(Path(tmp) / algo, algorithm=algo, runs=32, spp=4, width=64, height=48, seed=2, progress=False)
            res.append(analyze(d, name=name))
        html = write_report(res, Path(tmp) / "report.html", dpi=110)
        shot = Path(tmp) / "shot.png"
        with tempfile.TemporaryDirectory() as profile:
            subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--user-data-dir={profile}",
                            f"--screenshot={shot}", "--window-size=1200,7000", "--force-device-scale-factor=0.8", html.resolve().as_uri()],
                           capture_output=True, timeout=180, check=False)
        img = Image.open(shot).convert("RGB")
        img = img.crop((0, 0, img.width, min(_content_height(img), _MAX_HEIGHT)))
        target = out / "report_screenshot.png"
        _quantized(img).save(target, optimize=True)
    return target


#: Colours of the screenshot's palette, and its height in pixels (the summary down to the SDpp figure; the noisy
#: example error images and spectra below would take it over 300 KB).
_COLOURS = 256
_MAX_HEIGHT = 2400


def _quantized(img):
    """``img`` on a palette of its median-cut colours plus the figures' own line colours, kept exact (no dither)."""
    from PIL import Image

    from ese_toolkit.plots.style import COLORS

    own = [int(c[i:i + 2], 16) for c in COLORS for i in (1, 3, 5)]
    base = img.quantize(colors=_COLOURS - len(COLORS), method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    palette = Image.new("P", (1, 1))
    palette.putpalette(base.getpalette()[: 3 * (_COLOURS - len(COLORS))] + own)
    return img.quantize(palette=palette, dither=Image.Dither.NONE)


def _content_height(img) -> int:
    """The screenshot's height down to its last non-white row, plus a margin."""
    import numpy as np

    px = np.asarray(img.convert("L"))
    rows = np.nonzero((px < 250).any(axis=1))[0]
    return int(min(px.shape[0], (rows[-1] + 24) if rows.size else px.shape[0]))


FIGURES = {"toy": toy, "expectation": expectation, "cbox": cbox, "luxcore": luxcore, "convergence": convergence,
           "report": report_screenshot}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="output folder (default: docs/figures)")
    ap.add_argument("--only", choices=sorted(FIGURES), action="append", help="make only this figure (repeatable)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.only or FIGURES:
        p = FIGURES[name](args.out)
        print(f"wrote {p.relative_to(ROOT) if p.is_relative_to(ROOT) else p} ({p.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
