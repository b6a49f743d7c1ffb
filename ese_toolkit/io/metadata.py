"""Per-render time and samples per pixel, and the renderer conventions they are read by.

Three sources, first match wins, looked up per file:

1. **Sidecar** ``<stem>.json`` beside the image (``render_0001.exr`` ->
   ``render_0001.json``), with keys ``time_s`` (seconds, float) and ``spp``
   (integer). ``ese render`` writes these. Unknown keys are ignored.
2. **Header attributes**, by the renderer conventions of
   :data:`METADATA_CONVENTIONS` (pbrt-v4's ``renderTimeSeconds`` and
   ``samplesPerPixel``, Blender's ``RenderTime`` and
   ``cycles.<view layer>.samples``, this toolkit's ``ese_time_s`` and
   ``ese_spp``, ...), in the registry's order.
3. **The file name**, in the paper's pattern
   ``..._sampleBudget_<spp>_timeBudget_<sec>...``.

Values are parsed strictly: a time string that is not in the renderer's
format, a negative or non-finite time, a fractional spp, is *ignored* (and
named in :attr:`RenderMeta.ignored`), never guessed.

References
----------
.. [1] pbrt-v4, ``src/pbrt/util/image.cpp`` (``ReadEXR``/``WriteEXR``):
   ``renderTimeSeconds`` (float attribute), ``samplesPerPixel`` (int attribute).
.. [2] Blender, ``source/blender/blenkernel/intern/image.cc`` (stamp data:
   ``RenderTime`` from ``BLI_timecode_string_from_time_simple``,
   ``source/blender/blenlib/intern/timecode.cc``: ``MM:SS.hh`` or
   ``HH:MM:SS.hh``) and Cycles ``intern/cycles/blender/session.cpp``
   (``stamp_view_layer_metadata``: ``cycles.<view layer>.samples``, the
   configured samples as a decimal string).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

__all__ = [
    "RenderMeta",
    "MetadataConvention",
    "METADATA_CONVENTIONS",
    "render_metadata",
    "write_sidecar",
    "sidecar_path",
    "parse_seconds",
    "parse_count",
    "parse_timecode",
    "renderer_name",
    "TIME_KEYS",
    "SPP_KEYS",
]


@dataclass(frozen=True)
class RenderMeta:
    """Time in seconds and samples per pixel of one render, ``None`` where unknown.

    ``source`` says where they came from (``sidecar``, ``header``, ``file
    name``, joined by ``+``); ``ignored`` names header values that were
    present but did not parse (``"RenderTime='1.5 min'"``).
    """

    time_s: float | None = None
    spp: int | float | None = None
    source: str = ""
    ignored: tuple[str, ...] = ()


# ------------------------------------------------------------------ parsers


def parse_seconds(v: Any) -> float:
    """A time in seconds: a finite, non-negative number (or its decimal string).

    Raises
    ------
    ValueError
        Anything else (``"1.5 min"``, ``-1``, ``nan``, ``True``).

    Examples
    --------
    >>> parse_seconds("2.5"), parse_seconds(3)
    (2.5, 3.0)
    """
    if isinstance(v, bool):
        raise ValueError(f"not a time: {v!r}")
    x = float(v)  # ValueError/TypeError for non-numbers
    if not math.isfinite(x) or x < 0:
        raise ValueError(f"not a time in seconds: {v!r}")
    return x


def parse_count(v: Any) -> int | float:
    """Samples per pixel: a positive finite number, or its decimal string.

    Whole values come back as ``int``; a fractional value is kept as the
    measured average (LuxCore's PATHCPU overshoots its halt spp: 16.0574).

    Examples
    --------
    >>> parse_count("16"), parse_count(4.0), parse_count(16.0574)
    (16, 4, 16.0574)
    """
    if isinstance(v, bool):
        raise ValueError(f"not a sample count: {v!r}")
    if isinstance(v, str) and not re.fullmatch(r"\s*\d+(?:\.\d+)?\s*", v):
        raise ValueError(f"not a sample count: {v!r}")
    x = float(v)  # ValueError/TypeError for non-numbers
    if not math.isfinite(x) or x <= 0:
        raise ValueError(f"not a positive sample count: {v!r}")
    return int(x) if x == int(x) else x


_TIMECODE = re.compile(r"(?:(\d{2,}):)?([0-5]\d):([0-5]\d)\.(\d{2})")


def parse_timecode(v: Any) -> float:
    """Blender's render time string (``BLI_timecode_string_from_time_simple``) in seconds.

    The two forms Blender writes: ``MM:SS.hh`` (``"00:00.36"``) and, from one
    hour, ``HH:MM:SS.hh`` (``"01:02:03.45"``); hundredths are truncated by
    Blender, so the value is exact to 0.01 s. Nothing else is accepted.

    Examples
    --------
    >>> parse_timecode("00:00.36"), parse_timecode("01:02:03.45")
    (0.36, 3723.45)
    """
    m = _TIMECODE.fullmatch(str(v).strip()) if isinstance(v, str) else None
    if m is None:
        raise ValueError(f"not a Blender time string (MM:SS.hh or HH:MM:SS.hh): {v!r}")
    h, mi, s, hun = (int(g) if g else 0 for g in m.groups())
    return round(h * 3600 + mi * 60 + s + hun / 100, 2)


# ------------------------------------------------------------------ registry


@dataclass(frozen=True)
class MetadataConvention:
    """How one renderer stores one quantity in an image header.

    Attributes
    ----------
    attribute
        The header key; ``{layer}`` stands for the view layer (Blender).
    quantity
        ``"time_s"`` or ``"spp"``.
    type
        The stored type (``float``, ``int``, ``string``).
    unit
        The unit of the stored value.
    parser
        ``f(value) -> float | int``; raises ``ValueError`` for values not in the convention.
    renderer
        Who writes it.
    source
        Where the convention was checked.
    """

    attribute: str
    quantity: str
    type: str
    unit: str
    parser: Callable[[Any], Any]
    renderer: str
    source: str


_PBRT = "pbrt-v4 src/pbrt/util/image.cpp (ReadEXR/WriteEXR)"
_BLENDER = "Blender source/blender/blenkernel/intern/image.cc stamp data; blenlib/intern/timecode.cc"
_CYCLES = "Blender intern/cycles/blender/session.cpp, stamp_view_layer_metadata"
_OURS = "this toolkit (ese render toy/mitsuba write it)"
_GENERIC = "this toolkit: generic names accepted since 0.1 (no renderer's documented convention)"

#: Name -> convention, in lookup order (the first key present that parses wins).
METADATA_CONVENTIONS: dict[str, MetadataConvention] = {
    c.attribute: c
    for c in (
        MetadataConvention("ese_time_s", "time_s", "float", "s", parse_seconds, "ese-toolkit", _OURS),
        MetadataConvention("ese_spp", "spp", "int", "samples/pixel", parse_count, "ese-toolkit", _OURS),
        MetadataConvention("renderTimeSeconds", "time_s", "float", "s", parse_seconds, "pbrt-v4", _PBRT),
        MetadataConvention("samplesPerPixel", "spp", "int", "samples/pixel", parse_count, "pbrt-v4", _PBRT),
        MetadataConvention("RenderTime", "time_s", "string MM:SS.hh or HH:MM:SS.hh", "s", parse_timecode, "Blender (Cycles, EEVEE)", _BLENDER),
        MetadataConvention("cycles.{layer}.samples", "spp", "string (decimal)", "samples/pixel", parse_count, "Blender Cycles", _CYCLES),
        MetadataConvention("time_s", "time_s", "float", "s", parse_seconds, "generic", _GENERIC),
        MetadataConvention("renderTime", "time_s", "float", "s", parse_seconds, "generic", _GENERIC),
        MetadataConvention("render_time", "time_s", "float", "s", parse_seconds, "generic", _GENERIC),
        MetadataConvention("timeBudget", "time_s", "float", "s", parse_seconds, "generic (the paper's file names)", _GENERIC),
        MetadataConvention("spp", "spp", "int", "samples/pixel", parse_count, "generic", _GENERIC),
        MetadataConvention("sampleBudget", "spp", "int", "samples/pixel", parse_count, "generic (the paper's file names)", _GENERIC),
        MetadataConvention("samples", "spp", "int", "samples/pixel", parse_count, "generic", _GENERIC),
        MetadataConvention("sampleCount", "spp", "int", "samples/pixel", parse_count, "generic", _GENERIC),
    )
}

#: Header keys read for the time and for spp (without the per-layer patterns).
TIME_KEYS = tuple(k for k, c in METADATA_CONVENTIONS.items() if c.quantity == "time_s" and "{" not in k)
SPP_KEYS = tuple(k for k, c in METADATA_CONVENTIONS.items() if c.quantity == "spp" and "{" not in k)
_NAME = re.compile(r"_sampleBudget_(\d+)_timeBudget_(\d+(?:\.\d+)?(?:[eE][+-]?\d+)?)")


def _view_layer(layer: str | None) -> str | None:
    """Blender's view layer of a channel layer key: ``ViewLayer.Combined`` -> ``ViewLayer``."""
    if not layer:
        return None
    key = layer.split("/")[-1]  # multi-part keys: part/layer
    return key.rpartition(".")[0] or None


def _keys_for(pattern: str, header: Mapping[str, Any], layer: str | None) -> list[str]:
    """The header keys a pattern stands for: the read layer's, else the only one present."""
    if "{layer}" not in pattern:
        return [pattern] if pattern in header else []
    head, _, tail = pattern.partition("{layer}")
    present = [k for k in header if k.startswith(head) and k.endswith(tail) and len(k) > len(head) + len(tail)]
    view = _view_layer(layer)
    if view is not None and head + view + tail in present:
        return [head + view + tail]
    return present if len(present) == 1 else []


def _from_header(header: Mapping[str, Any], layer: str | None) -> tuple[float | None, int | None, list[str]]:
    found: dict[str, Any] = {}
    ignored: list[str] = []
    for pattern, conv in METADATA_CONVENTIONS.items():
        for key in _keys_for(pattern, header, layer):
            try:
                value = conv.parser(header[key])
            except (TypeError, ValueError):
                ignored.append(f"{key}={header[key]!r} ({conv.renderer}: {conv.type}, {conv.unit})")
                continue
            found.setdefault(conv.quantity, value)
    return found.get("time_s"), found.get("spp"), ignored


def _from_sidecar(data: Any) -> tuple[float | None, int | None]:
    if not isinstance(data, Mapping):
        return None, None
    out: list[Any] = []
    for key, parse in (("time_s", parse_seconds), ("spp", parse_count)):
        try:
            out.append(parse(data[key]) if key in data else None)
        except (TypeError, ValueError):
            out.append(None)
    return out[0], out[1]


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


def render_metadata(path: str | PathLike, header: Mapping[str, Any] | None = None, *, layer: str | None = None) -> RenderMeta:
    """Time and spp of the render at ``path``, from sidecar, header or file name.

    Parameters
    ----------
    path
        The image file (its sidecar and name are looked at).
    header
        Its header attributes (see :func:`ese_toolkit.io.read_header`).
    layer
        The layer being read (``ViewLayer.Combined``): picks Blender's
        ``cycles.<view layer>.samples`` among several view layers.

    Examples
    --------
    >>> render_metadata("/nowhere/pt_sampleBudget_19_timeBudget_10.23.exr")
    RenderMeta(time_s=10.23, spp=19, source='file name', ignored=())
    >>> render_metadata("/nowhere/x.exr", {"RenderTime": "00:01.50", "cycles.ViewLayer.samples": "4"})
    RenderMeta(time_s=1.5, spp=4, source='header', ignored=())
    """
    p = Path(path)
    side = sidecar_path(p)
    time_s = spp = None
    sources = []
    ignored: list[str] = []
    if side.is_file():
        try:
            t, s = _from_sidecar(json.loads(side.read_text()))
        except (OSError, ValueError):
            t = s = None
        if t is not None or s is not None:
            time_s, spp = t, s
            sources.append("sidecar")
    if header and (time_s is None or spp is None):
        t, s, ignored = _from_header(header, layer)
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
    return RenderMeta(time_s=time_s, spp=spp, source="+".join(sources), ignored=tuple(ignored))


# ------------------------------------------------------------------ names

#: Header key -> renderer it identifies (a key only that renderer writes).
_RENDERER_KEYS = (
    ("ese_variant", "Mitsuba 3"),
    ("ese_algorithm", "toy"),
    ("renderTimeSeconds", "pbrt-v4"),
    ("cycles.", "Cycles"),
)
#: Header keys naming the integrator / algorithm.
_INTEGRATOR_KEYS = ("ese_integrator", "ese_algorithm", "integrator", "renderengine.type")


def renderer_name(header: Mapping[str, Any]) -> str | None:
    """``"<renderer> <integrator>"`` from header keys, or ``None`` when the header does not say.

    Examples
    --------
    >>> renderer_name({"ese_variant": "scalar_rgb", "ese_integrator": "path"})
    'Mitsuba 3 path'
    >>> renderer_name({"cycles.ViewLayer.samples": "4"})
    'Cycles'
    >>> renderer_name({"cycles.ViewLayer.samples": "4", "Software": "Blender 5.0.1"})
    'Blender Cycles'
    """
    renderer = next((name for key, name in _RENDERER_KEYS if any(k == key or (key.endswith(".") and k.startswith(key)) for k in header)), None)
    if renderer == "Cycles" and str(header.get("Software", "")).startswith("Blender"):
        renderer = "Blender Cycles"  # Blender's stamp writes Software = "Blender 5.0.1"
    integrator = next((str(header[k]) for k in _INTEGRATOR_KEYS if k in header and str(header[k]).strip()), None)
    if renderer == "toy":
        return f"toy {integrator}" if integrator else "toy"
    parts = [x for x in (renderer, integrator) if x]
    return " ".join(parts) if parts else None
