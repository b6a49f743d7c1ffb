"""The convergence section of ``report.html``: what ``ese convergence --out`` wrote, as tables and its figure.

:func:`ese_toolkit.report.render_report` places it after the analyses (or
alone, for ``ese report CONV_FOLDER``): one table of the rates (``beta``
with its interval and the p-value of ``beta = 1``, the self-convergence
verdict and its ``b²`` floor), one table of the sets (budget, N, ``E[MSE]``
with its interval, the proxy's prediction and the measured / predicted
ratio), the three-panel figure of :mod:`ese_toolkit.rates.plots`, and the
messages. Names are whole in the tables.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["convergence_section", "convergence_figure", "CONVERGENCE_CAPTION"]

#: How to read the convergence figure (its caption in the report).
CONVERGENCE_CAPTION = (
    "Left: E[MSE] of each set against its budget, log-log, with the fitted rate E[MSE] ~ b^-beta (band: the beta interval) "
    "and the proxy's prediction from the smallest set (dashed); an unbiased Monte Carlo method has beta = 1. Middle: beta "
    "per frequency band. Right: self-convergence of the largest set: E[MSE_k] of k-averages of its renders; a floor b\u00b2 "
    "above 0 means the renders converge to something other than the reference."
)


def _rates_table(results: Sequence[Any], esc: Any, num: Any) -> str:
    head = ["algorithm", "budget axis", "beta", "its interval", "p (beta = 1)", "self-convergence", "b\u00b2 floor", "its interval"]
    rows = []
    for r in results:
        sc = r.self_convergence
        b2 = r.bias2
        rows.append("<tr>" + "".join([
            f"<td><b>{esc(r.label or 'set')}</b></td>", f"<td>{esc(r.budget_axis)}</td>",
            f"<td class='num'>{num(r.beta.value, '.3f')}</td>", f"<td class='num'>[{num(r.beta.low, '.3f')}, {num(r.beta.high, '.3f')}]</td>",
            f"<td class='num'>{num(r.p_rate_one, '.3g')}</td>", f"<td>{esc(sc.verdict if sc is not None else 'not run')}</td>",
            f"<td class='num'>{num(b2.value) if b2 is not None else '&ndash;'}</td>",
            f"<td class='num'>" + (f"[{num(b2.low)}, {num(b2.high)}]" if b2 is not None else "&ndash;") + "</td>",
        ]) + "</tr>")
    return _table("rates", head, rows)


def _sets_table(results: Sequence[Any], esc: Any, num: Any) -> str:
    head = ["algorithm", "set", "budget", "N", "E[MSE]", "its interval", "predicted", "measured / predicted", "its interval"]
    rows = []
    for r in results:
        for s in r.sets:
            rows.append("<tr>" + "".join([
                f"<td>{esc(r.label or 'set')}</td>", f"<td><code>{esc(s.label or s.path)}</code></td>",
                f"<td class='num'>{num(s.budget, 'g')}</td>", f"<td class='num'>{s.n}</td>",
                f"<td class='num'>{num(s.expected_mse)}</td>", f"<td class='num'>[{num(s.low)}, {num(s.high)}]</td>",
                f"<td class='num'>{num(s.predicted)}</td>", f"<td class='num'>{num(s.ratio, '.3g')}</td>",
                f"<td class='num'>" + (f"[{num(s.ratio_low, '.3g')}, {num(s.ratio_high, '.3g')}]" if s.ratio_low is not None else "&ndash;") + "</td>",
            ]) + "</tr>")
    return _table("convergence-sets", head, rows)


def _table(ident: str, head: Sequence[str], rows: Sequence[str]) -> str:
    return (f"<div class='scroll'><table id='{ident}'><thead><tr>" + "".join(f"<th>{h}</th>" for h in head)
            + "</tr></thead><tbody>" + "".join(rows) + "</tbody></table></div>")


def convergence_figure(results: Sequence[Any], fmt: str, *, dpi: float) -> bytes:
    """The three-panel figure (:func:`~ese_toolkit.rates.plots.plot_convergence_study`) as PNG or SVG bytes."""
    from ..plots import figure_bytes
    from .plots import plot_convergence_study

    return figure_bytes(plot_convergence_study(results), fmt, dpi=dpi)


def convergence_section(results: Sequence[Any], *, esc: Any, num: Any, figure_uri: str | None) -> str:
    """The HTML of the convergence section: rates, sets, the figure (a data URI, or ``None`` for tables only), messages, estimators.

    ``esc`` and ``num`` are the report's HTML escaping and number formatting.
    """
    parts = ["<h2>Convergence</h2>", _rates_table(results, esc, num), "<h3>Sets</h3>", _sets_table(results, esc, num)]
    if figure_uri is not None:
        parts.append(f"<figure class='wide'><img id='fig-convergence-study' alt='convergence' src='{figure_uri}'>"
                     f"<figcaption><b>Convergence.</b> {esc(CONVERGENCE_CAPTION)}</figcaption></figure>")
    msgs = [f"<li>{esc(r.label or 'set')}: {esc(m)}</li>" for r in results for m in r.messages]
    if msgs:
        parts.append("<h3>Messages</h3><ul id='convergence-messages'>" + "".join(msgs) + "</ul>")
    est = dict.fromkeys((k, v) for r in results for k, v in r.estimators.items())
    if est:
        parts.append("<h3>Estimators</h3><dl>" + "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in est) + "</dl>")
    return "".join(parts)
