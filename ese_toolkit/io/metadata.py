"""Per-render time and samples per pixel.

Three sources, first match wins, looked up per file:

1. **Sidecar** ``<stem>.json`` beside the image (``render_0001.exr`` ->
   ``render_0001.json``), with keys ``time_s`` (seconds, float) and ``spp``
   (integer). ``ese render`` writes these. Unknown keys are ignored.
2. **EXR header attributes**: time from ``ese_time_s``, ``time_s``,
   ``renderTime``, ``render_time`` or ``timeBudget``; spp from ``ese_spp``,
   ``spp``, ``sampleBudget``, ``samples`` or ``sampleCount``.
3. **The file name**, in the paper's pattern
   ``..._sampleBudget_<spp>_timeBudget_<sec>...``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

__all__ = ["RenderMeta", "render_metadata", "write_sidecar", "TIME_KEYS", "SPP_KEYS"]

TIME_KEYS = ("ese_time_s", "time_s", "renderTime", "render_time", "timeBudget")
SPP_KEYS = ("ese_spp", "spp", "sampleBudget", "samples", "sampleCount")
_NAME = re.compile(r"_sampleBudget_(\d+)_timeBudget_(\d+(?:\.\d+)?(?:[eE][+-]?\d+)?)")


@dataclass(frozen=True)
class RenderMeta:
    """Time in seconds and samples per pixel of one render, ``None`` where unknown."""

    time_s: float | None = None
    spp: int | None = None
    source: str = ""


def _num(v: Any, kind: type) -> Any:
    try:
        x = kind(float(v)) if kind is int else float(v)
    except (TypeError, ValueError):
        return None
    if kind is float and (not math.isfinite(x) or x < 0):
        return None
    return x


def _from_mapping(m: Mapping[str, Any]) -> tuple[float | None, int | None]:
    t = next((_num(m[k], float) for k in TIME_KEYS if k in m), None)
    s = next((_num(m[k], int) for k in SPP_KEYS if k in m), None)
    return t, s


def sidecar_path(path: str | PathLike) -> Path:
    """Where the sidecar of ``path`` lives."""
    p = Path(path)
    return p.with_suffix(".json")


def write_sidecar(path: str | PathLike, *, time_s: float | None = None, spp: int | None = None) -> Path:
    """Write the sidecar of the image at ``path``; returns its path."""
    data: dict[str, Any] = {}
    if time_s is not None:
        data["time_s"] = float(time_s)
    if spp is not None:
        data["spp"] = int(spp)
    out = sidecar_path(path)
    out.write_text(json.dumps(data) + "\n")
    return out


def render_metadata(path: str | PathLike, header: Mapping[str, Any] | None = None) -> RenderMeta:
    """Time and spp of the render at ``path``, from sidecar, header or file name.

    Examples
    --------
    >>> render_metadata("/nowhere/pt_sampleBudget_19_timeBudget_10.23.exr")
    RenderMeta(time_s=10.23, spp=19, source='file name')
    """
    p = Path(path)
    side = sidecar_path(p)
    time_s = spp = None
    sources = []
    if side.is_file():
        try:
            t, s = _from_mapping(json.loads(side.read_text()))
        except (OSError, ValueError):
            t = s = None
        if t is not None or s is not None:
            time_s, spp = t, s
            sources.append("sidecar")
    if header and (time_s is None or spp is None):
        t, s = _from_mapping(header)
        if (time_s is None and t is not None) or (spp is None and s is not None):
            sources.append("header")
        time_s = time_s if time_s is not None else t
        spp = spp if spp is not None else s
    if time_s is None or spp is None:
        m = _NAME.search(p.name)
        if m:
            sources.append("file name")
            spp = spp if spp is not None else int(m.group(1))
            time_s = time_s if time_s is not None else float(m.group(2))
    return RenderMeta(time_s=time_s, spp=spp, source="+".join(sources))
