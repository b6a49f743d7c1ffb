"""PFM, HDR, TIFF, PNG and whatever else OpenImageIO reads."""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from os import PathLike
from typing import Any

import numpy as np

from ..errors import ReadError
from .image import Image, select_group

__all__ = ["read_oiio", "read_oiio_header", "read_oiio_layers"]


def _open(path: str | PathLike) -> Any:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        msg = oiio.geterror().strip().splitlines()
        raise ReadError(f"not a readable image ({msg[-1] if msg else 'unknown format'})")
    return inp


@lru_cache(maxsize=1)
def _pfm_reads_bottom_up() -> bool:
    """Whether OpenImageIO returns PFM rows in file order (bottom row first).

    PFM stores rows bottom to top; OpenImageIO 3.2 hands them back unflipped.
    Probed once on a two-row file written to the spec, so a fixed OpenImageIO
    is handled too.
    """
    import os
    import tempfile

    import OpenImageIO as oiio

    fd, name = tempfile.mkstemp(suffix=".pfm")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(b"Pf\n1 2\n-1.0\n" + np.array([0.0, 1.0], "<f4").tobytes())  # bottom 0, top 1
        inp = oiio.ImageInput.open(name)
        top = float(np.asarray(inp.read_image(0, 0, 0, 1, "float")).ravel()[0])
        inp.close()
        return top == 0.0
    finally:
        os.unlink(name)


def _attrs(spec: Any) -> dict[str, Any]:
    out = {}
    for p in spec.extra_attribs:
        v = p.value
        out[p.name] = v if isinstance(v, (int, float, str)) else str(v)
    return out


def _pixel_type(spec: Any) -> str:
    """How the file stores its channels, as OpenImageIO names the types (``uint8``, ``half``, ``float``; ``+``-joined when mixed)."""
    formats = list(getattr(spec, "channelformats", ()) or ()) or [spec.format]
    return "+".join(sorted({str(f) for f in formats}))


def read_oiio_header(path: str | PathLike) -> dict[str, Any]:
    """Extra attributes and the size, without reading pixels."""
    inp = _open(path)
    try:
        spec = inp.spec()
        attrs = _attrs(spec)
        attrs["dataWindow"] = [[spec.x, spec.y], [spec.x + spec.width - 1, spec.y + spec.height - 1]]
        return attrs
    finally:
        inp.close()


def _layer_groups(names: list[str]) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for n in names:
        lay, _, base = n.rpartition(".")
        groups.setdefault(lay, []).append(base)
    return groups


def read_oiio_layers(path: str | PathLike) -> tuple[dict[str, list[str]], str]:
    """Layer key -> base channel names, and the compression (``""`` if none is named), without decoding pixels."""
    inp = _open(path)
    try:
        spec = inp.spec()
        return _layer_groups(list(spec.channelnames)), str(spec.get_string_attribute("compression", "")).upper()
    finally:
        inp.close()


def read_oiio(
    path: str | PathLike,
    *,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    threads: int = 1,
) -> Image:
    """Read an image through OpenImageIO, as float32."""
    inp = _open(path)
    try:
        spec = inp.spec()
        names = list(spec.channelnames)
        groups = _layer_groups(names)
        # A lone unnamed grey channel is luminance.
        if len(names) == 1 and channels is None and layer is None:
            key, chosen = "", (names[0],)
        else:
            key, chosen = select_group(groups, layer=layer, channels=channels, what=str(path))
        data = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if data is None:
            raise ReadError(f"could not decode pixels ({inp.geterror().strip() or 'truncated?'})")
        data = np.asarray(data, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
        if Path(path).suffix.lower() == ".pfm" and _pfm_reads_bottom_up():
            data = data[::-1]
        full = [f"{key}.{c}" if key else c for c in chosen]
        idx = [names.index(c) for c in full]
        pixels = data[:, :, idx]
        return Image.from_pixels(
            pixels,
            channels=tuple(c if len(names) > 1 else "Y" for c in chosen),
            layer=key,
            origin=(spec.x, spec.y),
            attributes=_attrs(spec),
            pixel_type=_pixel_type(spec),
        )
    finally:
        inp.close()
