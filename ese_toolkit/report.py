"""A self-contained HTML report of one or more analyses.

One file, no network references: the figures are embedded (base64 PNG, or
SVG as a data URI), the style sheet is inline. It holds

- a summary table: N, ``E[MSE]`` with its interval and the interval's method,
  its split ``bias2 + variance`` (:mod:`ese_toolkit.analysis.bias`), RMSE, s and t (the paper's caption numbers, all raw MSE), ``E[MSE] x mean
  time`` (MSE·s, with its interval) where times are known, and, for several
  analyses, each one's ``E[MSE]`` relative to the first;
- a units note: what is raw and which analyses' spectra, SDpp and error
  images are time-normalised (x s, x sqrt(s));
- the figures of :mod:`ese_toolkit.plots`, each with a caption saying how to
  read it; several analyses share one ESE axis, one convergence axis and one
  SDpp colour scale (time-normalised and raw spectra or SDpp are not drawn
  together);
- the files that were skipped, and why;
- provenance: the options of each analysis, the toolkit version, the input
  folder, the file counts and the dates.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from ._validate import check_choice
from .errors import InputError

__all__ = ["write_report", "render_report", "mixed_units", "REPORT_FIGURES", "FIGURE_EMBEDS", "UNIT_OPTIONS"]

#: Figures of the report, in order: ``kind -> (heading, how to read it)``.
REPORT_FIGURES: dict[str, tuple[str, str]] = {
    "thumbnails": (
        "Reference and mean render",
        "The reference and the mean of each analysis's renders, tone-mapped alike (one exposure, sRGB): a wrong scene, "
        "camera or exposure shows here first. The reference is read from its file, or rebuilt in luminance as the mean "
        "render minus the mean error.",
    ),
    "ese": (
        "Error Spectrum Ensemble",
        "Radially averaged error power against frequency. Renders are sorted by MSE and split into percentile "
        "bands; the filled areas span the band pairs 0-10/90-100, 10-20/80-90 and 20-50/50-80 %, the thick "
        "line is the mean over all renders. A flat curve is independent per-pixel noise (Monte Carlo); more "
        "power at low frequencies is error correlated across pixels (MCMC); upper bands lifted flat across all "
        "frequencies are isolated outliers (fireflies).",
    ),
    "convergence": (
        "Predicted convergence",
        "The proxy's prediction of the expected MSE at k times the budget of one short render: E[MSE] / k, "
        "with its confidence band. Read it as an equal-budget comparison without equal-time renders: at a "
        "given budget the lower line wins. It assumes the 1/k rate of an unbiased algorithm; biased or merely "
        "consistent methods converge more slowly than drawn. Lines are drawn only when analyses are compared, and only for "
        "sets whose renders vary, are independent and show no bias (bias\u00b2 interval reaching 0); the others keep their dot.",
    ),
    "bias": (
        "Bias",
        "Top: the mean error (mean render minus reference) per pixel on one symmetric scale, blue below the reference, red "
        "above; an unbiased set is noise around white, a biased one (clamping, a missing light path) shows structure. "
        "Bottom: E[MSE] = bias\u00b2 + variance for each analysis: bias\u00b2 (dark, with its interval in black) is what "
        "more renders never remove, so a set that looks better on E[MSE] but carries bias\u00b2 converges to the wrong image.",
    ),
    "mse": (
        "Per-render MSE",
        "The MSE of every short render, sorted; the dashed line is E[MSE], the shaded span its confidence "
        "interval, dotted lines the ensemble band borders. A steep right tail means a few renders dominate "
        "E[MSE] (heavy tails), and the interval is then less trustworthy.",
    ),
    "sdpp": (
        "Standard deviation per pixel (SDpp)",
        "sqrt(mean over renders of e_n^2) per pixel, against the reference: where in the image the error is. "
        "Several analyses share one colour scale.",
    ),
    "errors": (
        "Example error images",
        "The error e_n of the lowest-, median- and highest-MSE render on one symmetric scale (blue below the "
        "reference, red above). Speckles are fireflies; blotches are correlated error.",
    ),
    "spectrum": (
        "Mean 2D error power spectrum",
        "The mean over renders of the error's 2D power spectrum, log scale, DC (frequency 0) at the centre. "
        "Isotropic noise is a uniform field; structure along the axes points to pixel-grid or sampler patterns.",
    ),
}

#: How figures are embedded: ``format -> MIME type``.
FIGURE_EMBEDS = {"png": "image/png", "svg": "image/svg+xml"}

_CSS = """
:root { --fg: #1b1f24; --muted: #57606a; --line: #d0d7de; --bg2: #f6f8fa; --warn: #9a6700; --warnbg: #fff8c5; }
* { box-sizing: border-box; }
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: var(--fg);
       max-width: 1120px; margin: 0 auto; padding: 24px 28px 48px; }
h1 { font-size: 1.7em; margin: 0 0 4px; }
h2 { font-size: 1.25em; margin: 2em 0 .6em; padding-bottom: .25em; border-bottom: 1px solid var(--line); }
h3 { font-size: 1.02em; margin: 1.2em 0 .4em; }
.sub { color: var(--muted); margin: 0 0 1.2em; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; width: 100%; font-size: .92em; margin: .4em 0 1em; }
th, td { padding: 6px 7px; border-bottom: 1px solid var(--line); text-align: left; vertical-align: top; }
th { background: var(--bg2); font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.name { min-width: 13em; }
table#summary { font-size: .86em; }
table#summary th, table#summary td { padding: 5px 4px; }
.ci { color: var(--muted); font-size: .86em; font-weight: normal; }
code, .mono { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: .9em; }
.caption { background: var(--bg2); padding: 8px 12px; border-radius: 6px; margin: .3em 0; }
.note { background: var(--warnbg); color: var(--warn); padding: 8px 12px; border-radius: 6px; margin: .5em 0; }
.figs { display: grid; grid-template-columns: repeat(auto-fit, minmax(480px, 1fr)); gap: 18px 28px; }
figure { margin: 0; }
figure.wide { grid-column: 1 / -1; }
figure img { display: block; max-width: 100%; height: auto; margin: 0 auto; }
figcaption { color: var(--muted); font-size: .88em; margin-top: 6px; }
figcaption b { color: var(--fg); }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 3px 16px; font-size: .9em; margin: .3em 0 1em; }
dt { color: var(--muted); }
dd { margin: 0; overflow-wrap: anywhere; }
footer { margin-top: 3em; color: var(--muted); font-size: .85em; }
"""

_WIDE = ("errors", "spectrum", "bias", "thumbnails", "sdpp")


def _esc(x: Any) -> str:
    return html.escape("" if x is None else str(x))


def _num(x: Any, fmt: str = ".4g") -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "&ndash;"
    return format(v, fmt) if math.isfinite(v) else "&ndash;"


def _data_uri(data: bytes, fmt: str) -> str:
    return f"data:{FIGURE_EMBEDS[fmt]};base64,{base64.b64encode(data).decode('ascii')}"


#: Options that change the units of E[MSE]: values differing between analyses cannot share an axis or a ratio.
#: (E[MSE] is the raw MSE in every analysis: time normalisation changes the units of the spectra, SDpp and error images only.)
UNIT_OPTIONS = {"relative": "relative and absolute (or differently relative)"}


def mixed_units(analyses: Sequence[Any]) -> str | None:
    """Why the analyses' E[MSE] values are not in one unit (``None`` when they are).

    Examples
    --------
    >>> class A:
    ...     def __init__(self, r): self.options = {"time_normalized": True, "relative": r}
    >>> mixed_units([A(False), A(False)]) is None, mixed_units([A("paper"), A(False)])
    (True, 'it mixes relative and absolute (or differently relative) analyses')
    """
    a0 = analyses[0]
    for key, what in UNIT_OPTIONS.items():
        if any((a.options.get(key) or False) != (a0.options.get(key) or False) for a in analyses[1:]):
            return f"it mixes {what} analyses"
    return None


def _figures(analyses: Sequence[Any], *, assets: Path | None, fmt: str, dpi: float) -> list[tuple[str, str]]:
    """``(kind, data URI)`` per report figure; for one analysis, files in ``assets`` are reused."""
    from .plots import figure_bytes, make_figure

    out = []
    mixed = mixed_units(analyses) if len(analyses) > 1 else None
    for kind in REPORT_FIGURES:
        if kind == "errors" and not all(all(k in a.examples for k in ("lowest", "median", "highest")) for a in analyses):
            continue
        if kind == "convergence" and len(analyses) == 1:
            out.append((kind, "error:one analysis: its prediction E[MSE]/k would be a slope -1 line through one point; "
                              "give two or more analyses to compare them at equal budget"))
            continue
        if kind == "convergence" and mixed:
            out.append((kind, f"error:the predicted E[MSE] lines cannot share one axis: {mixed}; analyse all with the same --relative setting"))
            continue
        if assets is not None and len(analyses) == 1 and (assets / f"{kind}.{fmt}").is_file():
            out.append((kind, _data_uri((assets / f"{kind}.{fmt}").read_bytes(), fmt)))
            continue
        try:
            fig = make_figure(kind, analyses)
        except InputError as exc:  # e.g. analyses that cannot share one axis
            out.append((kind, "error:" + str(exc)))
            continue
        out.append((kind, _data_uri(figure_bytes(fig, fmt, dpi=dpi), fmt)))
    return out


def _t(a: Any) -> str:
    spp, sec = a.mean_spp, a.mean_time_s
    if spp is None and sec is None:
        return "&ndash;"
    return f"{_num(spp, 'g') if spp is not None else '?'} &times; {_num(sec, '.3g') + ' s' if sec is not None else '?'}"


def _summary_table(analyses: Sequence[Any]) -> str:
    many = len(analyses) > 1
    e0 = analyses[0].expected_mse.value
    conf = {a.expected_mse.confidence for a in analyses}
    ci = f"{conf.pop():.0%} interval" if len(conf) == 1 else "interval"
    sub = f"<br><span class='ci'>[{ci}]</span>"
    head = ["algorithm", "N", "size", "E[MSE]" + sub, "bias&sup2;" + sub, "variance", "RMSE", "s", "t (spp &times; s)"]
    mixed = mixed_units(analyses) if many else None
    timed = any(a.mse_x_mean_time is not None for a in analyses)
    if timed:
        head += ["E[MSE] &times; mean t (MSE&middot;s)" + sub]
    if many:
        head.append(f"<span title='{_esc(analyses[0].name)}'>E[MSE] / first</span>")
    head.append("skipped")
    rows = []
    for a in analyses:
        e = a.expected_mse
        n_in = a.options.get("n_inputs")
        cells = [
            f"<td class='name'><b>{_esc(a.name)}</b></td>",
            f"<td class='num'>{a.n}" + (f" <span class='sub'>of {n_in}</span>" if n_in and n_in != a.n else "") + "</td>",
            f"<td class='num'>{a.width}&times;{a.height}</td>",
            f"<td class='num mse' title='{_esc(e.method)}'>{_num(e.value)}<br><span class='ci'>[{_num(e.low, '.3g')}, {_num(e.high, '.3g')}]"
            + ("" if e.reliable else " &#9888;") + "</span></td>",
            *_split_cells(a),
            f"<td class='num'>{_num(a.rmse)}</td>",
            f"<td class='num'>{_num(a.rmse_sd)}</td>",
            f"<td class='num'>{_t(a)}</td>",
        ]
        if timed:
            cells += _timed_cells(a)
        if many and mixed:
            cells.append(f"<td class='num' title='{_esc(mixed)}'>&ndash;</td>")
        elif many:
            cells.append(f"<td class='num'>{_num(e.value / e0 if e0 else float('nan'), '.3g')}</td>")
        cells.append(f"<td class='num'>{len(a.skipped)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    table = "<div class='scroll'><table id='summary'><thead><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>" + "".join(rows) + "</tbody></table></div>"
    methods = dict.fromkeys((a.options.get("interval_method") or a.expected_mse.method, a.expected_mse.method) for a in analyses)
    table += "<p class='sub'>Interval method" + ("s" if len(methods) > 1 else "") + ": " + "; ".join(
        f"<code>{_esc(k)}</code>: {_esc(v)}" for k, v in methods) + ".</p>"
    caps = "".join(f"<div class='caption mono'>{_esc(a.caption)}, N={a.n}</div>" for a in analyses)
    notes = []
    for a in analyses:
        ind = a.options.get("independence") or {}
        if ind.get("independent") is False:
            notes.append(f"<div class='note independence'>&#9888; {_esc(a.name)}: {_esc(ind.get('message'))}</div>")
        if not a.expected_mse.reliable and ind.get("independent") is not False:
            notes.append(f"<div class='note'>&#9888; {_esc(a.name)}: the E[MSE] interval may not hold: {_esc(a.expected_mse.note)}</div>")
    units = [_units_note(analyses, timed=timed)]
    if any(a.options.get("relative") for a in analyses):
        units.append("Errors are relative to the reference (see the error form under provenance).")
    unit_html = "".join(f"<p class='sub'>{u}</p>" for u in units)
    if mixed:
        unit_html += (f"<div class='note' id='mixed-units'>&#9888; The E[MSE] values are not in one unit: {_esc(mixed)}. "
                      "No ratio to the first analysis is given and no convergence plot is drawn; "
                      "analyse all with the same --relative setting to compare them.</div>")
    return table + "<h3>Captions (paper form)</h3>" + caps + "".join(notes) + unit_html


def _split_cells(a: Any) -> list[str]:
    """The bias² (with its interval) and variance cells of one analysis's row: they sum to E[MSE]."""
    b2, var = a.bias_variance
    return [f"<td class='num bias2' title='{_esc(b2.method)}'>{_num(b2.value)}<br><span class='ci'>[{_num(b2.low, '.3g')}, {_num(b2.high, '.3g')}]</span></td>",
            f"<td class='num variance'>{_num(var)}</td>"]


def _timed_cells(a: Any) -> list[str]:
    """The ``E[MSE] x mean time`` cells of one analysis's row (dashes without times)."""
    iv = a.mse_x_mean_time
    if iv is None:
        return ["<td class='num msetime' title='not every render has a time'>&ndash;</td>"]
    return [f"<td class='num msetime' title='{_esc(iv.method)}'>{_num(iv.value)}<br><span class='ci'>[{_num(iv.low, '.3g')}, {_num(iv.high, '.3g')}]"
            + ("" if iv.reliable else " &#9888;") + "</span></td>"]


def _units_note(analyses: Sequence[Any], *, timed: bool) -> str:
    """What is raw and what is time-normalised, per analysis (never one claim for all when they differ)."""
    out = ("E[MSE], its interval, RMSE, s and the captions are the plain (raw) MSE of each analysis, not time-normalised. "
           "E[MSE] = bias&sup2; + variance: variance is the pixel mean of s&sup2; (the per-pixel sample variance of the error, N&minus;1), "
           "bias&sup2; the pixel mean of (mean render &minus; reference)&sup2; &minus; s&sup2;/N (unbiased for the squared bias, "
           "so it scatters around 0 for an unbiased set; t interval from the U-statistic variance).")
    if timed:
        out += (" E[MSE] &times; mean t is the equal-time figure (the inverse efficiency, MSE&middot;s): "
                "mean over renders of MSE times mean render time; its interval linearises the product over the (MSE, time) pairs.")
    tn = [a for a in analyses if a.options.get("time_normalized")]
    if tn:
        names = "all analyses" if len(tn) == len(analyses) else ", ".join(_esc(a.name) for a in tn)
        scales = ", ".join(f"{_esc(a.name)}: {_num(a.spectrum_scale, '.3g')} s" for a in tn)
        out += (f" The spectra, ensemble, SDpp and example error images of {names} are time-normalised "
                f"(errors multiplied by sqrt(mean render time); {scales}): power in units &times; s, SDpp and errors &times; &radic;s.")
        if len(tn) < len(analyses):
            out += " Those of the others are raw, so the two kinds are not drawn on one axis or colour scale."
    return out


def _figures_html(figs: Sequence[tuple[str, str]], n: int) -> str:
    parts = []
    for kind, uri in figs:
        heading, how = REPORT_FIGURES[kind]
        cls = " class='wide'" if kind == "errors" or (kind in _WIDE and n > 1) else ""
        if uri.startswith("error:"):
            body = f"<div class='note'>not drawn: {_esc(uri[6:])}</div>"
        else:
            body = f"<img id='fig-{kind}' alt='{_esc(heading)}' src='{uri}'>"
        parts.append(f"<figure{cls}>{body}<figcaption><b>{_esc(heading)}.</b> {_esc(how)}</figcaption></figure>")
    return "<div class='figs'>" + "".join(parts) + "</div>"


def _skipped_html(analyses: Sequence[Any]) -> str:
    rows = [f"<tr><td>{_esc(a.name)}</td><td><code>{_esc(f)}</code></td><td>{_esc(r)}</td></tr>" for a in analyses for f, r in a.skipped]
    if not rows:
        return "<p id='skipped'>None: every input file was used.</p>"
    return ("<table id='skipped'><thead><tr><th>analysis</th><th>file</th><th>reason</th></tr></thead><tbody>"
            + "".join(rows) + "</tbody></table>")


_PROVENANCE = (
    ("input", "input"),
    ("input_dir", "input folder"),
    ("renders_dir", "renders folder"),
    ("loaded_from", "loaded from"),
    ("reference", "reference"),
    ("n_inputs", "files found"),
    ("convention", "spectrum convention"),
    ("convention_description", "spectrum definition"),
    ("color", "colour mode"),
    ("quantity", "error computed on"),
    ("relative", "relative error"),
    ("error_form", "error form"),
    ("time_normalized", "spectra time-normalised"),
    ("time_scale", "time scale (s)"),
    ("time_normalization", "time normalisation"),
    ("borders", "band borders (%)"),
    ("confidence", "confidence"),
    ("interval_method", "interval method"),
    ("layer", "layer"),
    ("channels", "channels"),
    ("reference_layer", "reference layer"),
    ("reference_channels", "reference channels"),
    ("compression", "compression (renders)"),
    ("pixel_type", "pixel type"),
    ("lossy_storage", "lossily stored renders"),
    ("toolkit_version", "toolkit version"),
    ("date", "analysed"),
)


def _provenance_html(analyses: Sequence[Any]) -> str:
    out = []
    for a in analyses:
        o = a.options
        items = [("renders used", f"{a.n}"), ("renders skipped", f"{len(a.skipped)}"), ("image size", f"{a.width} x {a.height}")]
        for key, label in _PROVENANCE:
            v = o.get(key)
            if v is None or v == "" or v == []:
                continue
            if isinstance(v, (list, tuple)):
                v = ", ".join(str(x) for x in v)
            if isinstance(v, dict):
                v = ", ".join(f"{k}: {x}" for k, x in v.items())
            items.append((label, v))
        dl = "".join(f"<dt>{_esc(k)}</dt><dd>{_esc(v)}</dd>" for k, v in items)
        out.append(f"<h3>{_esc(a.name)}</h3><dl class='provenance'>{dl}</dl>")
    return "".join(out)


def _convergence_html(results: Sequence[Any], *, fmt: str, dpi: float, figures: bool) -> str:
    """The convergence section (:mod:`ese_toolkit.rates.report`), its figure drawn in memory."""
    from .rates.report import convergence_figure, convergence_section

    uri = _data_uri(convergence_figure(results, fmt, dpi=dpi), fmt) if figures else None
    return convergence_section(results, esc=_esc, num=_num, figure_uri=uri)


def render_report(
    analyses: Any,
    *,
    convergence: Sequence[Any] = (),
    assets: str | PathLike | None = None,
    title: str | None = None,
    figure_format: str = "png",
    dpi: float = 150,
    figures: bool = True,
) -> str:
    """The report as one HTML string (see :func:`write_report`)."""
    from . import __version__
    from .plots import as_list

    conv = list(convergence)
    items = as_list(analyses) if not conv or analyses else []
    check_choice("figure_format", figure_format, FIGURE_EMBEDS)
    names = ", ".join([a.name for a in items] + [r.label or "convergence" for r in conv])
    if title:
        head = title
    elif len(items) + len(conv) > 1:  # the names are whole in the tables; a heading of three long names is a paragraph
        head = f"Error Spectrum Ensemble: {len(items)} analyses" if items and not conv else f"Convergence: {len(items) + len(conv)} results"
    else:
        head = f"Error Spectrum Ensemble: {names}" if items else f"Convergence: {names}"
    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    figs = _figures(items, assets=Path(assets) if assets is not None else None, fmt=figure_format, dpi=dpi) if figures and items else []
    n_skipped = sum(len(a.skipped) for a in items)
    what = [f"{len(items)} analys{'is' if len(items) == 1 else 'es'}"] if items else []
    what += [f"{len(conv)} convergence stud{'y' if len(conv) == 1 else 'ies'}"] if conv else []
    body = (
        f"<h1>{_esc(head)}</h1>"
        f"<p class='sub'>{' and '.join(what)} &middot; report written {_esc(now)} by ese-toolkit {_esc(__version__)} "
        "&middot; method: Celarek, Jakob, Wimmer, Lehtinen, <i>Quantifying the Error of Light Transport Algorithms</i>, CGF 38(4), EGSR 2019</p>"
    )
    if items:
        body += (
            "<h2>Summary</h2>" + _summary_table(items)
            + "<h2>Figures</h2>" + (_figures_html(figs, len(items)) if figures else "<p id='no-figures'>Not drawn (written with --no-plots).</p>")
        )
    if conv:
        body += _convergence_html(conv, fmt=figure_format, dpi=dpi, figures=figures)
    if items:
        body += f"<h2>Skipped files ({n_skipped})</h2>" + _skipped_html(items) + "<h2>Provenance</h2>" + _provenance_html(items)
    body += (
        f"<footer>ese-toolkit {_esc(__version__)}. Self-contained: figures are embedded; this file makes no network requests.</footer>"
    )
    return (
        "<!doctype html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<meta name='generator' content='ese-toolkit {_esc(__version__)}'>"
        f"<title>{_esc(head)}</title><style>{_CSS}</style></head><body>{body}</body></html>\n"
    )


def write_report(
    analyses: Any,
    path: str | PathLike,
    *,
    convergence: Sequence[Any] = (),
    assets: str | PathLike | None = None,
    title: str | None = None,
    figure_format: str = "png",
    dpi: float = 150,
    figures: bool = True,
) -> Path:
    """Write a self-contained ``report.html`` for one or more analyses.

    Parameters
    ----------
    analyses
        One analysis or several (shown side by side: one ESE axis, one
        convergence axis, SDpp on a shared scale, one table); may be empty
        when ``convergence`` is given.
    path
        The HTML file to write (its folder is created).
    assets
        A folder holding the figures :func:`ese_toolkit.plots.save_analysis_plots`
        wrote for a single analysis (``ese.png``, ...); they are embedded as
        they are instead of being drawn again. Figures not found there, and
        every figure of a multi-analysis report, are drawn in memory.
    title
        Page heading; default: the analyses' names.
    figure_format
        ``"png"`` (base64) or ``"svg"`` (vector, as a data URI).
    dpi
        Resolution of drawn PNG figures.
    figures
        ``False``: the tables only (no figure is drawn, matplotlib is not
        imported): what ``ese analyze --no-plots`` writes.
    convergence
        :class:`~ese_toolkit.rates.Convergence` results (``ese convergence
        --out`` folders, :func:`~ese_toolkit.rates.load_convergence`): their
        rates, sets and figure in a section of their own
        (:mod:`ese_toolkit.rates.report`).

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from ese_toolkit import analyze
    >>> rng = np.random.default_rng(0)
    >>> a = analyze([rng.normal(1, 0.1, (16, 16)) for _ in range(10)], np.ones((16, 16)), name="noise", workers=1)
    >>> p = write_report([a], os.path.join(tempfile.mkdtemp(), "report.html"))
    >>> text = p.read_text()
    >>> text.count("<img "), "http://" in text, "E[MSE]" in text
    (7, False, True)
    """
    text = render_report(analyses, convergence=convergence, assets=assets, title=title, figure_format=figure_format, dpi=dpi, figures=figures)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    return p
