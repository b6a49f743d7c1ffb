"""The reader registry (after colour-science's ``READ_IMAGE_METHODS``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from ..errors import ReadError
from .exr import read_exr, read_exr_header
from .image import Image
from .oiio import read_oiio, read_oiio_header

__all__ = ["READ_IMAGE_METHODS", "READ_HEADER_METHODS", "read_image", "read_header", "method_for"]

#: Reader name -> ``f(path, *, layer, channels, threads) -> Image``.
READ_IMAGE_METHODS: dict[str, Callable[..., Image]] = {
    "OpenEXR": read_exr,
    "OpenImageIO": read_oiio,
}
#: Reader name -> ``f(path) -> dict`` of header attributes (incl. ``dataWindow``).
READ_HEADER_METHODS: dict[str, Callable[..., dict[str, Any]]] = {
    "OpenEXR": read_exr_header,
    "OpenImageIO": read_oiio_header,
}


def method_for(path: str | PathLike, method: str | None = None) -> str:
    """The reader name for ``path``: OpenEXR for ``.exr``, OpenImageIO otherwise."""
    if method is not None:
        if method not in READ_IMAGE_METHODS:
            raise ValueError(f"method must be one of {sorted(READ_IMAGE_METHODS)}; got {method!r}")
        return method
    return "OpenEXR" if Path(path).suffix.lower() == ".exr" else "OpenImageIO"


def read_image(
    path: str | PathLike,
    *,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    method: str | None = None,
    threads: int = 1,
) -> Image:
    """Read one image with the reader chosen by ``method`` or by extension.

    Raises
    ------
    ReadError
        With a one-line reason: missing file, unreadable or truncated data,
        or no matching layer/channels (the message lists what the file has).
    """
    p = Path(path)
    if not p.is_file():
        raise ReadError(f"no such file: {p}")
    return READ_IMAGE_METHODS[method_for(p, method)](p, layer=layer, channels=channels, threads=threads)


def read_header(path: str | PathLike, *, method: str | None = None) -> dict[str, Any]:
    """Header attributes of ``path`` without decoding pixels."""
    p = Path(path)
    if not p.is_file():
        raise ReadError(f"no such file: {p}")
    return READ_HEADER_METHODS[method_for(p, method)](p)
