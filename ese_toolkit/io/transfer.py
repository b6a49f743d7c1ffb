"""How stored values map to linear radiance: refusing non-linear inputs unless their decoding is named.

The method needs linear radiance: EXR, PFM, HDR and float TIFF store it.
8- and 16-bit integer files and files OpenImageIO tags as sRGB or
gamma-encoded (PNG, JPEG, 8-bit TIFF) store display values; comparing them
raw with a linear reference gives an E[MSE] off by an order of magnitude. Such
a file is refused (:class:`~ese_toolkit.errors.ReadError`) unless the caller
names its decoding, a key of :data:`INPUT_TRANSFERS`:

- ``"srgb"``: the exact sRGB EOTF (IEC 61966-2-1) [1]_,
  ``v / 12.92`` for ``v <= 0.04045``, else ``((v + 0.055) / 1.055) ** 2.4``,
  on the values OpenImageIO decodes to ``[0, 1]`` (``code / 255`` for 8 bits);
  the same curve as OpenImageIO's ``ImageBufAlgo.colorconvert`` from
  ``srgb_rec709_scene`` to ``lin_rec709_scene`` (tested against it);
- ``"linear"``: the user asserts the stored values are linear; they are used as decoded.

Float files are linear and are never transformed, whatever the option.

References
----------
.. [1] IEC 61966-2-1:1999, Multimedia systems and equipment - Colour
   measurement and management - Part 2-1: Default RGB colour space - sRGB.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InputError, ReadError
from .image import Image

__all__ = ["INPUT_TRANSFERS", "check_transfer", "encoding_of", "apply_transfer", "srgb_to_linear"]


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """The sRGB EOTF (IEC 61966-2-1): encoded values in ``[0, 1]`` to linear, in the input's float dtype.

    Examples
    --------
    >>> [round(float(x), 6) for x in srgb_to_linear(np.array([0.0, 0.04045, 0.5, 1.0]))]
    [0.0, 0.003131, 0.214041, 1.0]
    """
    a = np.asarray(v)
    a = a if a.dtype in (np.float32, np.float64) else a.astype(np.float64)
    low = a <= 0.04045
    out = np.power((np.maximum(a, 0.04045) + 0.055) / 1.055, 2.4, dtype=a.dtype)
    return np.where(low, a / 12.92, out).astype(a.dtype, copy=False)


def _linear(v: np.ndarray) -> np.ndarray:
    return v


#: Name -> ``f(encoded plane) -> linear plane``: how a non-linear input is decoded.
INPUT_TRANSFERS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "srgb": srgb_to_linear,
    "linear": _linear,
}

#: 8- and 16-bit integer pixel types (OpenImageIO's ``spec.format`` names): display-coded unless tagged linear.
#: (EXR's 32-bit ``uint`` channels hold ids and counts, not display values; they are left as they are.)
_INTEGER = ("uint8", "int8", "uint16", "int16")


def check_transfer(transfer: str | None) -> str | None:
    """``None`` or a key of :data:`INPUT_TRANSFERS` (case-insensitive); ``InputError`` otherwise."""
    if transfer is None:
        return None
    if not isinstance(transfer, str) or transfer.lower() not in INPUT_TRANSFERS:
        raise InputError(f"input_transfer must be one of {', '.join(INPUT_TRANSFERS)} or None; got {transfer!r}")
    return transfer.lower()


def encoding_of(img: Image) -> str | None:
    """Why ``img`` does not hold linear values (``"8-bit uint8, colour space srgb_rec709_scene"``), or ``None`` when it does.

    Non-linear: an integer pixel type not tagged linear by OpenImageIO's
    ``oiio:ColorSpace``, or any pixel type tagged sRGB, gamma or display.

    Examples
    --------
    >>> px = np.zeros((1, 1, 3), np.float32)
    >>> encoding_of(Image.from_pixels(px, ("R", "G", "B"), pixel_type="uint8", attributes={"oiio:ColorSpace": "srgb_rec709_scene"}))
    '8-bit (uint8), colour space srgb_rec709_scene'
    >>> encoding_of(Image.from_pixels(px, ("R", "G", "B"), pixel_type="float")) is None
    True
    """
    space = str(img.attributes.get("oiio:ColorSpace", "") or "")
    low = space.lower()
    types = set(img.pixel_type.split("+")) if img.pixel_type else set()
    integer = sorted(t for t in types if t in _INTEGER)
    tagged_linear = low.startswith("lin") or "linear" in low or low in ("raw", "rec709", "scene_linear")
    tagged_display = any(w in low for w in ("srgb", "gamma", "g22", "g18", "display", "rec1886")) and not tagged_linear
    if not (tagged_display or (integer and not tagged_linear)):
        return None
    bits = {"uint8": "8-bit", "int8": "8-bit", "uint16": "16-bit", "int16": "16-bit"}
    kind = f"{bits[integer[0]]} ({integer[0]})" if integer else (img.pixel_type or "unknown type")
    return f"{kind}, colour space {space}" if space else f"{kind}, no colour space named"


def apply_transfer(img: Image, transfer: str | None, *, what: str) -> Image:
    """``img`` with linear values: as it is when linear, decoded by ``transfer`` when not, else ``ReadError``.

    Parameters
    ----------
    img
        An image as a reader returned it.
    transfer
        ``None`` (refuse non-linear input) or a key of :data:`INPUT_TRANSFERS`.
    what
        The file, for the message.

    Raises
    ------
    ReadError
        ``img`` is not linear (:func:`encoding_of`) and ``transfer`` is ``None``.
    """
    why = encoding_of(img)
    if why is None:
        return img
    if transfer is None:
        raise ReadError(
            f"{what}: not linear ({why}): name its decoding with --input-transfer srgb (decode the sRGB curve) "
            "or --input-transfer linear (the values are linear as stored)"
        )
    f = INPUT_TRANSFERS[transfer]
    attrs: dict[str, Any] = {**img.attributes, "ese:input_transfer": transfer}
    return replace(img, planes=tuple(np.ascontiguousarray(f(p)) for p in img.planes), attributes=attrs)
