"""What CI systems read from the gates: JUnit XML, the GitHub job summary, and the compare report.

- :func:`junit_xml` / :func:`write_junit`: one ``<testcase>`` per gate, the
  bias check (:func:`ese_toolkit.gates.check`) and, for
  :func:`ese_toolkit.gates.compare`, the ratio test and the candidate's bias
  check. A testcase has ``<failure>`` when its gate failed (the verdict's
  messages in the body), ``<skipped>`` when it is inconclusive and the
  policy is ``inconclusive="pass"`` (or when it did not run: no reference);
  an inconclusive gate under ``inconclusive="fail"`` is a failure. The
  schema is the common JUnit one (Jenkins, GitLab, GitHub test reporters,
  pytest's ``--junitxml``) [1]_.
- :func:`step_summary` / :func:`append_step_summary`: a short markdown
  block (the verdict, the ratio with its interval, the reasons) appended
  to the file ``$GITHUB_STEP_SUMMARY`` names [2]_.
- :func:`write_compare_report`: ``report.html`` of a comparison, both
  sides side by side (:func:`ese_toolkit.report.render_report`) with the
  verdict, the band table and the bias check above them.

References
----------
.. [1] JUnit XML as read by CI systems: testsuites/testsuite/testcase with
   failure, error and skipped children (the format of Ant's JUnit task,
   used by pytest ``--junitxml``).
.. [2] GitHub Actions, "Adding a job summary": markdown appended to the file
   ``$GITHUB_STEP_SUMMARY`` is shown on the run's summary page.
"""

from __future__ import annotations

import datetime as _dt
import html
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from ._validate import check_choice
from .errors import InputError

__all__ = ["GateCase", "gate_cases", "junit_xml", "write_junit", "step_summary", "append_step_summary", "write_compare_report", "SUMMARY_ENV"]

#: The environment variable GitHub Actions sets to the job summary's file.
SUMMARY_ENV = "GITHUB_STEP_SUMMARY"

_POLICIES = ("fail", "pass")


@dataclass(frozen=True)
class GateCase:
    """One gate of a result as a test case: ``status`` is ``"passed"``, ``"failed"`` or ``"skipped"``.

    ``verdict`` is the gate's own word (``unbiased``, ``regression``, ...),
    ``message`` its one-line reason, ``details`` every message of the verdict.
    """

    name: str
    status: str
    verdict: str
    message: str
    details: tuple[str, ...]


def _is_compare(result: Any) -> bool:
    return hasattr(result, "bands") and hasattr(result, "ratio")


def _status(verdict: str, bad: Sequence[str], inconclusive: str) -> str:
    if verdict in bad:
        return "failed"
    if verdict == "inconclusive":
        return "skipped" if inconclusive == "pass" else "failed"
    return "passed"


def _reason(messages: Sequence[str], verdict: str) -> str:
    """The first message without its ``verdict: `` prefix."""
    head = messages[0] if messages else verdict
    return head[len(verdict) + 2:] if head.startswith(verdict + ": ") else head


def _bias_case(bias: Any, inconclusive: str, *, name: str = "bias check") -> GateCase:
    msgs = tuple(bias.messages)
    return GateCase(name, _status(bias.verdict, ("biased",), inconclusive), bias.verdict, _reason(msgs, bias.verdict), msgs)


def gate_cases(result: Any, *, inconclusive: str | None = None) -> list[GateCase]:
    """The gates of a :class:`~ese_toolkit.gates.CheckResult` or :class:`~ese_toolkit.gates.CompareResult` as test cases.

    Parameters
    ----------
    result
        What :func:`ese_toolkit.gates.check` or :func:`ese_toolkit.gates.compare` returned.
    inconclusive
        ``"fail"`` or ``"pass"``: an inconclusive gate is a failure, or
        skipped. Default: the compare result's own policy, else ``"fail"``.

    Returns
    -------
    list of GateCase
        ``[bias check]`` for a check; ``[ratio test, bias check]`` for a compare
        (the bias check skipped when it did not run).
    """
    policy = inconclusive if inconclusive is not None else getattr(result, "inconclusive", "fail")
    if not isinstance(policy, str) or policy not in _POLICIES:
        policy = "fail"
    check_choice("inconclusive", policy, _POLICIES)
    if not _is_compare(result):
        return [_bias_case(result, policy)]
    msgs = tuple(result.messages)
    ratio = GateCase("ratio test", _status(result.verdict, ("regression",), policy), result.verdict, _reason(msgs, result.verdict), msgs)
    if result.bias is None:
        why = next((m for m in msgs if "not checked for bias" in m), "the candidate was not checked for bias")
        return [ratio, GateCase("bias check", "skipped", "not run", why, (why,))]
    return [ratio, _bias_case(result.bias, policy)]


def _suite_name(result: Any) -> str:
    inputs = getattr(result, "inputs", None) or {}
    if _is_compare(result):
        side = (inputs.get("candidate") or {}) if isinstance(inputs, dict) else {}
        return f"ese compare: {side.get('path') or side.get('input') or 'candidate'}"
    return f"ese check: {inputs.get('renders') or 'renders'}"


def junit_xml(result: Any, *, inconclusive: str | None = None, name: str | None = None) -> str:
    """JUnit XML of a gate's result: one ``<testcase>`` per gate (see the module's docstring).

    Parameters
    ----------
    result
        A :class:`~ese_toolkit.gates.CheckResult` or :class:`~ese_toolkit.gates.CompareResult`.
    inconclusive
        ``"fail"`` (an inconclusive gate is a ``<failure>``) or ``"pass"`` (``<skipped>``);
        default as :func:`gate_cases`.
    name
        The test suite's name; default ``"ese check: RENDERS"`` or ``"ese compare: CANDIDATE"``.

    Returns
    -------
    str
        The XML document.

    Examples
    --------
    >>> import numpy as np, xml.etree.ElementTree as ET
    >>> from ese_toolkit.gates import check
    >>> rng = np.random.default_rng(0)
    >>> ref = np.full((16, 16), 0.5)
    >>> r = check(1.1 * ref + rng.normal(0, 0.05, (12, 16, 16)), ref)
    >>> root = ET.fromstring(junit_xml(r))
    >>> [(c.get("name"), [e.tag for e in c]) for c in root.iter("testcase")]
    [('bias check', ['failure', 'system-out'])]
    """
    cases = gate_cases(result, inconclusive=inconclusive)
    suite_name = name or _suite_name(result)
    cls = "ese.compare" if _is_compare(result) else "ese.check"
    counts = {s: sum(c.status == s for c in cases) for s in ("failed", "skipped")}
    stamp = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    attrs = {"tests": str(len(cases)), "failures": str(counts["failed"]), "errors": "0", "skipped": str(counts["skipped"])}
    root = ET.Element("testsuites", {"name": "ese-toolkit", **attrs})
    suite = ET.SubElement(root, "testsuite", {"name": suite_name, **attrs, "time": "0", "timestamp": stamp})
    props = ET.SubElement(suite, "properties")
    for k, v in _properties(result).items():
        ET.SubElement(props, "property", {"name": k, "value": str(v)})
    for c in cases:
        tc = ET.SubElement(suite, "testcase", {"classname": cls, "name": c.name, "time": "0"})
        body = "\n".join(c.details)
        if c.status == "failed":
            ET.SubElement(tc, "failure", {"message": c.message, "type": c.verdict}).text = body
        elif c.status == "skipped":
            ET.SubElement(tc, "skipped", {"message": c.message}).text = body
        ET.SubElement(tc, "system-out").text = body
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _properties(result: Any) -> dict[str, Any]:
    from . import __version__

    p: dict[str, Any] = {"verdict": result.verdict, "toolkit_version": getattr(result, "toolkit_version", "") or __version__}
    if _is_compare(result):
        p.update(metric=result.metric, ratio=f"{result.ratio:.6g}", low=f"{result.low:.6g}", high=f"{result.high:.6g}",
                 confidence=result.confidence, alpha=result.alpha)
        digest = (result.reference or {}).get("digest") if isinstance(result.reference, dict) else None
    else:
        p.update(p_value=f"{result.p_value:.6g}", alpha=result.alpha, n_renders=result.n)
        digest = getattr(result, "reference_digest", None)
    if digest:
        p["reference_digest"] = digest
    return p


def write_junit(result: Any, path: str | PathLike, *, inconclusive: str | None = None) -> Path:
    """Write :func:`junit_xml` of ``result`` to ``path`` (its folder created); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(junit_xml(result, inconclusive=inconclusive), encoding="utf-8")
    return p


_ICON = {"passed": "✅", "failed": "❌", "skipped": "⚠️"}


def step_summary(result: Any, *, inconclusive: str | None = None) -> str:
    """A short markdown summary of a gate's result: the verdict, the ratio with its interval (compare), the reasons.

    Examples
    --------
    >>> import numpy as np
    >>> from ese_toolkit.gates import check
    >>> rng = np.random.default_rng(1)
    >>> ref = np.full((16, 16), 0.5)
    >>> print(step_summary(check(ref + rng.normal(0, 0.05, (12, 16, 16)), ref)).splitlines()[0])
    ### ese check: UNBIASED ✅
    """
    cases = gate_cases(result, inconclusive=inconclusive)
    worst = "failed" if any(c.status == "failed" for c in cases) else ("skipped" if any(c.status == "skipped" for c in cases) else "passed")
    if _is_compare(result):
        word = result.verdict.upper() + (" + BIASED CANDIDATE" if result.biased else "")
        lines = [f"### ese compare: {word} {_ICON[worst]}", "",
                 f"- **{result.metric} ratio** candidate/baseline: **{result.ratio:.4g}**, {result.confidence:.0%} interval "
                 f"[{result.low:.4g}, {result.high:.4g}], one-sided p(worse) = {result.p_value:.3g} at alpha = {result.alpha_ratio:g}",
                 f"- baseline {result.baseline:.4g} ({result.n_baseline} renders), candidate {result.candidate:.4g} ({result.n_candidate} renders)"]
    else:
        lines = [f"### ese check: {result.verdict.upper()} {_ICON[worst]}", "",
                 f"- {result.n} renders, global p = {result.p_value:.3g} at alpha = {result.alpha:g} ({result.test}-test, {result.correction})"]
    lines += [f"- {c.name}: **{c.verdict}** ({c.status})" + ("" if c.name == "ratio test" else f": {c.message}") for c in cases]
    reasons = list(getattr(result, "inconclusive_reasons", ()) or ()) + [f"warning: {w}" for w in (getattr(result, "warnings", ()) or ())]
    lines += [f"- {r}" for r in reasons]
    return "\n".join(lines) + "\n\n"


def append_step_summary(result: Any, path: str | PathLike | None = None, *, inconclusive: str | None = None) -> Path | None:
    """Append :func:`step_summary` to ``path`` (default: the file ``$GITHUB_STEP_SUMMARY`` names); ``None`` when neither is set."""
    target = path if path is not None else os.environ.get(SUMMARY_ENV)
    if not target:
        return None
    p = Path(target)
    with p.open("a", encoding="utf-8") as fh:
        fh.write(step_summary(result, inconclusive=inconclusive))
    return p


def _compare_section(result: Any) -> str:
    """The verdict, messages, band table and bias check of a comparison as HTML."""
    e = html.escape
    cases = gate_cases(result)
    rows = "".join(f"<tr><td>{e(c.name)}</td><td>{e(c.verdict)}</td><td>{e(c.status)}</td><td>{e(c.message)}</td></tr>" for c in cases)
    out = [f"<h2>Verdict: {e(result.verdict.upper())}{' + BIASED CANDIDATE' if result.biased else ''} (gate {'fails' if result.failed else 'passes'})</h2>",
           f"<p>{e(result.metric)} ratio candidate/baseline = <b>{result.ratio:.4g}</b>, {result.confidence:.0%} interval "
           f"[{result.low:.4g}, {result.high:.4g}] ({e(result.method)}); one-sided p(worse) = {result.p_value:.3g}.</p>",
           "<table id='gates'><tr><th>gate</th><th>verdict</th><th>status</th><th>why</th></tr>" + rows + "</table>",
           "<ul>" + "".join(f"<li>{e(m)}</li>" for m in result.messages) + "</ul>",
           "<h2>Bands (ESE power ratio candidate/baseline)</h2>" + _bands_html(result.bands)]
    bias = result.bias
    if bias is not None:
        out.append(f"<h2>Bias check of the candidate: {e(bias.verdict.upper())}</h2><p>{e(bias.summary_line())}</p>"
                   "<ul>" + "".join(f"<li>{e(m)}</li>" for m in bias.messages) + "</ul>")
    return "".join(out)


def _bands_html(bands: Any) -> str:
    cols = [c for c in ("band", "range", "ratio", "low", "high", "worse", "better") if c in bands.columns]
    head = "".join(f"<th>{c}</th>" for c in cols)
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else html.escape(str(v))  # noqa: E731
    body = "".join("<tr>" + "".join(f"<td>{fmt(getattr(r, c))}</td>" for c in cols) + "</tr>" for r in bands.itertuples())
    return f"<table id='bands'><tr>{head}</tr>{body}</table>"


def write_compare_report(result: Any, path: str | PathLike, *, figures: bool = True) -> Path:
    """Write ``report.html`` of a comparison: the verdict, the band table, the bias check, and both sides side by side.

    Parameters
    ----------
    result
        A :class:`~ese_toolkit.gates.CompareResult` holding its two analyses (``analyses``).
    path
        The HTML file (its folder is created).
    figures
        ``False``: tables only (no matplotlib).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from .report import render_report

    analyses = getattr(result, "analyses", None)
    if not analyses:
        raise InputError("this comparison does not hold its two analyses (made by an older ese-toolkit?); run compare again")
    text = render_report(list(analyses), title=f"ese compare: {' vs '.join(a.name for a in analyses)}", figures=figures)
    section = _compare_section(result)
    marker = "<h2>Summary</h2>"
    text = text.replace(marker, section + marker, 1) if marker in text else text.replace("<body>", "<body>" + section, 1)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    return p
