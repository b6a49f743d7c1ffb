"""A self-contained HTML report: summary table, figures embedded, skipped files, provenance."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["write_report"]


def _img(path: Path) -> str:
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'


def write_report(analyses: Sequence[Any], path: str | Path, *, assets: str | Path | None = None) -> Path:
    """Write ``report.html`` for one or more analyses; figures come from ``assets``."""
    from . import __version__

    p = Path(path)
    rows = []
    for a in analyses:
        e = a.expected_mse
        rows.append(
            f"<tr><td>{html.escape(a.name)}</td><td>{a.n}</td><td>{e.value:.6g}</td>"
            f"<td>[{e.low:.6g}, {e.high:.6g}]</td><td>{html.escape(e.method)}</td>"
            f"<td>{a.rmse:.6g}</td><td>{a.rmse_sd:.6g}</td><td>{len(a.skipped)}</td></tr>"
        )
    skipped = "".join(f"<li><code>{html.escape(f)}</code>: {html.escape(r)}</li>" for a in analyses for f, r in a.skipped)
    figs = ""
    if assets is not None:
        figs = "".join(_img(Path(assets) / n) for n in ("ese.png", "sdpp.png"))
    prov = "".join(
        f"<li>{html.escape(a.name)}: input {html.escape(str(a.options.get('input')))}, reference {html.escape(str(a.options.get('reference')))}, "
        f"convention {a.options.get('convention')}, color {a.options.get('color')}, date {a.options.get('date')}</li>"
        for a in analyses
    )
    p.write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>ESE report</title>"
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}td,th{padding:4px 8px;border-bottom:1px solid #ddd}img{max-width:48%}</style>"
        "</head><body><h1>Error Spectrum Ensemble report</h1>"
        "<table><tr><th>name</th><th>N</th><th>E[MSE]</th><th>interval</th><th>method</th><th>RMSE</th><th>s</th><th>skipped</th></tr>"
        + "".join(rows)
        + f"</table>{figs}<h2>Skipped files</h2><ul>{skipped or '<li>none</li>'}</ul>"
        f"<h2>Provenance</h2><ul>{prov}<li>ese-toolkit {__version__}</li></ul></body></html>\n"
    )
    return p
