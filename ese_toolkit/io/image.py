"""The in-memory image every reader returns, and channel selection."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import ReadError

__all__ = ["Image", "select_group"]


@dataclass(frozen=True)
class Image:
    """Pixels of one image, as read.

    Attributes
    ----------
    planes
        One ``H x W`` C-contiguous array per channel (float32 or float64), as
        OpenEXR decodes them: the analysis works on them without interleaving.
    channels
        Channel names without layer prefix, e.g. ``("R", "G", "B")`` or ``("Y",)``.
    layer
        The layer (or part) the channels came from; ``""`` for none.
    origin
        ``(x, y)`` of the data window's top-left pixel.
    attributes
        Header attributes (EXR) or extra attributes (OpenImageIO).
    pixel_type
        How the channels were stored: ``half``, ``float``, ``uint`` (joined
        by ``+`` when mixed); ``""`` when the reader does not say.
    compression
        The file's compression (``ZIP``, ``PIZ``, ``DWAA``, ...); ``""`` when unknown.

    Examples
    --------
    >>> img = Image.from_pixels(np.zeros((2, 3, 3), np.float32), ("R", "G", "B"))
    >>> img.pixels.shape, len(img.planes), img.planes[0].flags.c_contiguous
    ((2, 3, 3), 3, True)
    """

    planes: tuple[np.ndarray, ...]
    channels: tuple[str, ...]
    layer: str = ""
    origin: tuple[int, int] = (0, 0)
    attributes: dict[str, Any] = field(default_factory=dict)
    pixel_type: str = ""
    compression: str = ""

    @classmethod
    def from_pixels(cls, pixels: np.ndarray, channels: tuple[str, ...], **kw: Any) -> Image:
        """An image from an interleaved ``H x W x C`` array (kept as :attr:`pixels`)."""
        img = cls(tuple(np.ascontiguousarray(pixels[:, :, c]) for c in range(pixels.shape[2])), channels, **kw)
        img.__dict__["pixels"] = pixels
        return img

    @cached_property
    def pixels(self) -> np.ndarray:
        """The ``H x W x C`` interleaved array of :attr:`planes` (made on first use)."""
        if len(self.planes) == 1:
            return self.planes[0][:, :, None]
        return np.stack(self.planes, axis=-1)

    @property
    def height(self) -> int:
        return int(self.planes[0].shape[0])

    @property
    def width(self) -> int:
        return int(self.planes[0].shape[1])


def _describe(groups: dict[str, list[str]]) -> str:
    parts = []
    for layer, names in groups.items():
        parts.append(f"{layer or '(no layer)'}: {','.join(names)}")
    return "; ".join(parts)


def _defaults(names: Sequence[str]) -> tuple[str, ...] | None:
    s = set(names)
    if {"R", "G", "B"} <= s:
        return ("R", "G", "B")
    if "Y" in s and not ({"X", "Z"} & s):
        return ("Y",)
    return None


def _only_layer_with(groups: dict[str, list[str]], channels: Sequence[str] | None) -> list[str]:
    """``[the only layer with channels]`` (default: R,G,B), or ``[]``: where an unprefixed layer is asked of a file that has none.

    A file whose channels are ``beauty.R/G/B/A`` and ``depth.Z`` is read from
    ``beauty`` when a run's layout is the unprefixed ``R,G,B``, as the reference already is.
    """
    want = set(channels) if channels is not None else {"R", "G", "B"}
    found = [g for g, names in groups.items() if want <= set(names)]
    return found if len(found) == 1 else []


def select_group(
    groups: dict[str, list[str]],
    *,
    layer: str | None,
    channels: Sequence[str] | None,
    what: str,
) -> tuple[str, tuple[str, ...]]:
    """Choose a layer and its channels among ``groups`` (layer -> base channel names).

    The default is the unprefixed layer's ``R,G,B`` (or ``Y``); else the only
    layer that has them; else a layer whose name ends in ``Combined`` (Blender).
    ``layer=""`` (unprefixed) of a file without unprefixed channels reads its
    only layer with ``channels`` (default R,G,B), if there is exactly one.
    Errors list what the file has.
    """
    if layer is not None:
        if layer in groups:  # an exact key (as resolved once per run) names one layer
            matches = [layer]
        else:
            matches = [g for g in groups if layer and (g.endswith("." + layer) or g.split("/")[0] == layer)]
        if not matches and layer == "":
            matches = _only_layer_with(groups, channels)
        if not matches:
            asked = repr(layer) if layer else "without a layer prefix"
            raise ReadError(f"{what}: no channels {asked}; the file has {_describe(groups)}" if not layer
                            else f"{what}: no layer {asked}; the file has {_describe(groups)}")
        candidates = matches
    else:
        candidates = list(groups)
    if channels is not None:
        want = tuple(channels)
        ok = [g for g in candidates if set(want) <= set(groups[g])]
        if not ok:
            raise ReadError(f"{what}: no layer with channels {','.join(want)}; the file has {_describe(groups)}")
        pick = "" if "" in ok else ok[0]
        return pick, want
    usable = [(g, _defaults(groups[g])) for g in candidates]
    usable = [(g, d) for g, d in usable if d is not None]
    if not usable and len(candidates) == 1 and len(groups[candidates[0]]) == 1:
        return candidates[0], tuple(groups[candidates[0]])
    if not usable:
        raise ReadError(
            f"{what}: no R,G,B or Y channels to read by default; choose with --layer/--channels. "
            f"The file has {_describe(groups)}"
        )
    for g, d in usable:
        if g == "":
            return g, d
    if len(usable) == 1:
        return usable[0]
    combined = [(g, d) for g, d in usable if g.split(".")[-1].lower() == "combined"]
    if len(combined) == 1:
        return combined[0]
    raise ReadError(
        f"{what}: several layers could be read ({', '.join(g for g, _ in usable)}); choose one with --layer"
    )
