"""The reader registry (after colour-science's ``READ_IMAGE_METHODS``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from ..errors import ReadError
from .exr import read_exr, read_exr_header, read_exr_layers
from .image import Image
from .oiio import read_oiio, read_oiio_header, read_oiio_layers

__all__ = ["READ_IMAGE_METHODS", "READ_HEADER_METHODS", "READ_LAYERS_METHODS", "read_image", "read_header", "read_layers", "method_for"]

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
#: Reader name -> ``f(path) -> (layer key -> base channel names, compression)``, headers only.
READ_LAYERS_METHODS: dict[str, Callable[..., tuple[dict[str, list[str]], str]]] = {
    "OpenEXR": read_exr_layers,
    "OpenImageIO": read_oiio_layers,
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


def read_layers(path: str | PathLike, *, method: str | None = None) -> tuple[dict[str, list[str]], str]:
    """The layers of ``path`` (layer key -> base channel names, as :func:`read_image` names them) and its compression.

    Reads headers only. Layer keys are what ``layer=`` of :func:`read_image`
    accepts; ``""`` is the unprefixed layer.

    Examples
    --------
    >>> import tempfile, os, numpy as np
    >>> from ese_toolkit.io import write_exr
    >>> p = os.path.join(tempfile.mkdtemp(), "x.exr")
    >>> write_exr(p, np.zeros((2, 2, 3)), channels=["ViewLayer.Combined.R", "ViewLayer.Combined.G", "ViewLayer.Combined.B"])
    >>> read_layers(p)
    ({'ViewLayer.Combined': ['B', 'G', 'R']}, 'ZIP')
    """
    p = Path(path)
    if not p.is_file():
        raise ReadError(f"no such file: {p}")
    return READ_LAYERS_METHODS[method_for(p, method)](p)
