"""The two sides of the regression gate: read as analyses, checked as a pair, and recorded.

- :func:`as_analysis`: a render folder, a saved analysis or an
  :class:`~ese_toolkit.analysis.Analysis`, as an Analysis with raw MSE.
- :func:`check_pair`: same size and conventions, or one readable line.
- :func:`check_references`: both sides analysed against the same reference,
  by the pixel digest of the decoded reference
  (``options["reference_digest"]``, :func:`ese_toolkit.independence.pixel_digest`);
  without a digest on a side (an analysis saved by an older version) by the
  reference's path and file size, and the messages say the references
  could not be verified.
- :func:`input_record`: what the JSON verdict records about a side.
- :func:`analysed_apart`: the two sides were analysed an hour or more apart
  (``options["date"]``), so their renders were not timed in one job.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["NO_REFERENCE", "analysed_apart", "as_analysis", "check_pair", "check_references", "dependence", "input_record", "is_saved_analysis"]

#: The reference label of an analysis made without a reference.
NO_REFERENCE = "mean of the renders"


def is_saved_analysis(x: Any) -> bool:
    """``x`` is a folder written by ``ese analyze --out`` (``summary.json`` and ``radial.npz``)."""
    from ..io.discovery import is_pathlike

    return is_pathlike(x) and (Path(str(x)) / "summary.json").is_file() and (Path(str(x)) / "radial.npz").is_file()


def as_analysis(x: Any, reference: Any, *, role: str, color, layer, channels, reference_layer, reference_channels, workers,
                messages: list[str], input_transfer: str | None = None, riders: Any = None, crop: Any = None) -> tuple[Any, bool, float]:
    """``(analysis, renders_at_hand, scale)``: ``analysis.mse`` is raw MSE; the raw radial spectra are ``analysis.radial / scale``.

    ``riders``: accumulators a render folder's analysis feeds (``analyze(riders=)``: the candidate's bias check);
    ``crop``: the region read (``analyze(crop=)``); a given analysis must have been made of the same region.
    """
    from ..analysis import Analysis, SkipWarning, analyze, load
    from ..analysis.layout import LayoutWarning
    from ..independence import IndependenceWarning

    if isinstance(x, Analysis) or is_saved_analysis(x):
        an, renders = (x if isinstance(x, Analysis) else load(x)), False
        made = an.options.get("crop")
        if crop is not None and (list(made) if made else None) != list(crop):
            raise InputError(f"{role}: its analysis was made of {'the region ' + ','.join(map(str, made)) if made else 'the whole image'}, "
                             f"not of the crop {','.join(map(str, crop))}; analyse it with the same crop")
    else:
        with warnings.catch_warnings(record=True) as caught:
            for category in (SkipWarning, LayoutWarning, IndependenceWarning):
                warnings.simplefilter("always", category)
            try:
                an = analyze(x, reference, time_normalize=False, color=color, layer=layer, channels=channels, reference_layer=reference_layer,
                             reference_channels=reference_channels, workers=workers, examples=False, input_transfer=input_transfer,
                             riders=riders, crop=crop)
            except InputError as exc:
                raise InputError(f"{role}: {exc}") from None
        for w in caught:
            if issubclass(w.category, (SkipWarning, LayoutWarning, IndependenceWarning)):
                messages.append(f"{role}: {w.message}")
        renders = True
    scale = float(an.options.get("time_scale") or 1.0) if an.options.get("time_normalized") else 1.0
    return an, renders, scale


def dependence(an_b, an_c) -> str:
    """Why the ratio cannot be trusted when a side's renders are not independent (:mod:`ese_toolkit.independence`), else ``""``."""
    for role, an in (("baseline", an_b), ("candidate", an_c)):
        ind = an.options.get("independence") or {}
        if ind.get("independent") is False:
            return f"the {role}'s {ind.get('message', 'renders are not independent (same seed?)')}"
    return ""


def check_pair(an_b, an_c, messages: list[str]) -> None:
    """Refuse sides of different sizes or conventions; say when MSE is against the renders' own mean."""
    if (an_b.width, an_b.height) != (an_c.width, an_c.height):
        raise InputError(f"baseline is {an_b.width}x{an_b.height} but candidate is {an_c.width}x{an_c.height}")
    for key in ("convention", "color", "relative"):
        vb, vc = an_b.options.get(key), an_c.options.get(key)
        if vb != vc:
            raise InputError(f"baseline and candidate were analysed with different {key}: {vb!r} vs {vc!r}")
    rl_b = an_b.options.get("reference") == NO_REFERENCE
    rl_c = an_c.options.get("reference") == NO_REFERENCE
    if rl_b != rl_c:
        messages.append("one set's MSE is against a reference, the other's against the mean of its own renders: the ratio mixes MSE with variance")
    elif rl_b:
        messages.append("no reference: each set's MSE is against the mean of its own renders (variance only; bias is invisible)")


def _identity(an) -> dict[str, Any]:
    label = an.options.get("reference")
    digest = an.options.get("reference_digest")
    size = None
    if label and label not in (NO_REFERENCE, "array"):
        p = Path(str(label))
        size = p.stat().st_size if p.is_file() else None
    return {"path": label, "digest": digest if isinstance(digest, str) and digest else None, "bytes": size}


def _short(d: str) -> str:
    return d[:12] + "..." if len(d) > 12 else d


def check_references(an_b, an_c, *, allow_different: bool, messages: list[str]) -> dict[str, Any]:
    """The reference record of the JSON verdict; refuse two sides analysed against different references.

    By pixel digest when both analyses record one; otherwise by path and
    file size (then ``verified`` is false and ``messages`` say so).

    Raises
    ------
    InputError
        The references differ and ``allow_different`` is false.
    """
    b, c = _identity(an_b), _identity(an_c)
    record = {"path": c["path"], "digest": c["digest"], "verified": False, "by": "none", "baseline": b, "candidate": c}
    if NO_REFERENCE in (b["path"], c["path"]) or not b["path"] or not c["path"]:
        return record
    if b["digest"] and c["digest"]:
        record.update(by="pixel digest", verified=True)
        differ = b["digest"] != c["digest"]
        what = f"pixel digests {_short(b['digest'])} vs {_short(c['digest'])}; {b['path']} vs {c['path']}"
    else:
        record["by"] = "path and file size"
        differ = b["bytes"] is not None and c["bytes"] is not None and b["bytes"] != c["bytes"]
        what = f"{b['path']} ({b['bytes']} bytes) vs {c['path']} ({c['bytes']} bytes)"
        if not differ:
            lacks = " and ".join(r for r, s in (("baseline", b), ("candidate", c)) if not s["digest"])
            same = "same path" if Path(str(b["path"])).resolve() == Path(str(c["path"])).resolve() else "different paths"
            messages.append(f"the references could not be verified: the {lacks}'s analysis records no reference digest (made by an older version?); "
                            f"compared by path and file size only ({same}: {what})")
    if differ and not allow_different:
        raise InputError(f"baseline and candidate were analysed against different references ({what}); "
                         "pass --allow-different-references (allow_different_references=True) to compare them anyway")
    if differ:
        messages.append(f"the two sides were analysed against different references ({what}): allowed, but the ratio compares errors against different images")
    return record


def input_record(x: Any, an) -> dict[str, Any]:
    """What the JSON verdict records about one side: its path (if any), its kind and the renders it was made from."""
    from ..analysis import Analysis
    from ..io.discovery import is_pathlike

    if isinstance(x, Analysis):
        kind, path = "analysis", None
    elif is_pathlike(x):
        kind, path = ("saved analysis" if is_saved_analysis(x) else "renders"), str(Path(str(x)).resolve())
    else:
        kind, path = "arrays", None
    o = an.options
    return {"path": path, "kind": kind, "input": o.get("input"), "renders_dir": o.get("renders_dir"), "n": int(an.n)}


def analysed_apart(an_b, an_c, *, hours: float = 1.0) -> str:
    """A warning when the two analyses' dates (``options["date"]``) are ``hours`` or more apart, else ``""``.

    Renders are timed when rendered, and no host or date is recorded with
    a render's time; two analyses made far apart (a cached baseline) are
    evidence that the renders come from two runs.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> analysed_apart(NS(options={"date": "2026-12-10T08:00:00+00:00"}), NS(options={"date": "2026-12-18T12:00:00+00:00"}))[:38]
    'the baseline was analysed 196 h before'
    """
    import datetime as dt

    try:
        db, dc = (dt.datetime.fromisoformat(str(an.options.get("date"))) for an in (an_b, an_c))
        gap = (dc - db).total_seconds() / 3600
    except (TypeError, ValueError):
        return ""
    if abs(gap) < hours:
        return ""
    first, second = ("baseline", "candidate") if gap > 0 else ("candidate", "baseline")
    return (f"the {first} was analysed {abs(gap):.0f} h before the {second} ({an_b.options.get('date')} vs {an_c.options.get('date')}): "
            "their renders were most likely timed in two runs")
