"""A region of interest: ``crop=(x, y, w, h)`` in pixels of the data window, applied where every render and the reference is decoded.

``x, y`` count from the top-left pixel of the image's data window (what the
file stores, so ``(0, 0)`` is its first pixel whatever the data window's
origin), ``w x h`` is the region's size. Every number of a run (E[MSE],
spectra, the gates' tests) is then that of the cropped arrays, as a plain
computation on ``image[y:y + h, x:x + w]`` gives it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["parse_crop", "check_crop", "crop_pixels", "cropped_size", "crop_decoded", "with_crop"]


def check_crop(crop: Any) -> tuple[int, int, int, int] | None:
    """``crop`` as ``(x, y, w, h)`` whole numbers (``x, y >= 0``, ``w, h >= 1``), or ``None``; ``InputError`` otherwise.

    Examples
    --------
    >>> check_crop([4, 2, 16, 12]), check_crop(None)
    ((4, 2, 16, 12), None)
    """
    if crop is None:
        return None
    try:
        vals = [int(v) for v in crop]
        exact = all(float(v) == int(v) for v in crop)
    except (TypeError, ValueError):
        raise InputError(f"crop must be four whole numbers x, y, width, height; got {crop!r}") from None
    if len(vals) != 4 or not exact or vals[0] < 0 or vals[1] < 0 or vals[2] < 1 or vals[3] < 1:
        raise InputError(f"crop must be x, y >= 0 and width, height >= 1 (pixels of the data window); got {crop!r}")
    return (vals[0], vals[1], vals[2], vals[3])


def parse_crop(text: str | None) -> tuple[int, int, int, int] | None:
    """``"X,Y,W,H"`` -> ``(x, y, w, h)`` (the ``--crop`` option).

    Examples
    --------
    >>> parse_crop("4,2,16,12")
    (4, 2, 16, 12)
    """
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise InputError(f"--crop must be X,Y,W,H in pixels, like 4,2,16,12; got {text!r}") from None
    if len(vals) != 4:
        raise InputError(f"--crop must be X,Y,W,H in pixels, like 4,2,16,12; got {text!r}")
    return check_crop(vals)


def crop_pixels(px: np.ndarray, crop: tuple[int, int, int, int], what: str) -> np.ndarray:
    """``px[y:y + h, x:x + w]`` (an ``H x W [x C]`` array); ``InputError`` when the region does not fit.

    Examples
    --------
    >>> crop_pixels(np.arange(12).reshape(3, 4), (1, 1, 2, 2), "a").tolist()
    [[5, 6], [9, 10]]
    """
    x, y, w, h = crop
    cropped_size(px.shape[:2], crop, what)
    return px[y:y + h, x:x + w]


def cropped_size(size: tuple[int, int], crop: tuple[int, int, int, int], what: str) -> tuple[int, int]:
    """``(h, w)`` of the crop, checked to fit in an image of ``size = (height, width)``.

    Examples
    --------
    >>> cropped_size((24, 32), (4, 2, 16, 12), "the renders")
    (12, 16)
    """
    x, y, w, h = crop
    if x + w > size[1] or y + h > size[0]:
        raise InputError(f"the crop {x},{y},{w},{h} does not fit in {what}, which is {size[1]}x{size[0]} (width x height)")
    return (h, w)


def crop_decoded(got: Any, crop: tuple[int, int, int, int] | None, what: str) -> Any:
    """A decoded render or reference cropped: an array, or an :class:`~ese_toolkit.io.Image` (its planes C-contiguous, its origin moved)."""
    if crop is None:
        return got
    if isinstance(got, np.ndarray):
        return np.ascontiguousarray(crop_pixels(got, crop, what))
    planes = tuple(np.ascontiguousarray(crop_pixels(p, crop, what)) for p in got.planes)
    ox, oy = got.origin
    return replace(got, planes=planes, origin=(ox + crop[0], oy + crop[1]))


def with_crop(items: Sequence[Any], crop: tuple[int, int, int, int] | None) -> list[Any]:
    """The render items, each to be decoded cropped (:class:`~ese_toolkit.analysis.read.Item` ``crop``)."""
    return list(items) if crop is None else [replace(it, crop=crop) for it in items]
