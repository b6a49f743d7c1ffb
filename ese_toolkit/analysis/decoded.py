"""The stream's decode stage for one chunk: each render decoded (the next one in a thread), validated and digested, in order.

:func:`decoded` is what a pass's chunk reduction iterates instead of calling
the reader itself: per item either a :class:`Decoded` (the planes as
:func:`~.read.load_planes` gives them, checked by :func:`~.read.validate_planes`,
with the time, the spp and the :func:`~ese_toolkit.independence.pixel_digest`)
or an :class:`Unused` (the one-line reason: the file killed a worker,
cannot be read, has the wrong size or channel count or NaN/Inf samples).
The next render is decoded in a thread (:func:`ese_toolkit.prefetch.prefetch`)
while one is reduced; a decoder crash names the item it was reading
(:func:`ese_toolkit.parallel.mark`). The bias gate's pass
(:func:`ese_toolkit.gates.stream.gate_chunk`) feeds its accumulator from it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..prefetch import prefetch
from .read import Item

__all__ = ["Decoded", "Unused", "decoded"]


@dataclass(frozen=True, eq=False)
class Decoded:
    """One usable render: its ``planes`` (``H x W`` each, float32 or float64), ``time_s``, ``spp`` (``None`` when unknown), ``digest``."""

    planes: tuple[np.ndarray, ...]
    time_s: float | None
    spp: float | None
    digest: str


@dataclass(frozen=True)
class Unused:
    """One render left out, with its one-line ``reason``; ``failed``: the decoder raised an error other than a skip."""

    reason: str
    failed: bool = False


def _load(it: Item, *, layer, channels, transfer) -> Any:
    from ..parallel import mark
    from .read import load_planes

    mark(it.index)  # decoded in the prefetch thread: a crash names this item
    return load_planes(it, layer=layer, channels=channels, transfer=transfer)


def _checked(got: Any, shape: tuple[int, int], n_channels: int | None) -> Decoded | Unused:
    from ..independence import pixel_digest
    from ..prefetch import Failed
    from .read import Skip, validate_planes

    if isinstance(got, Failed):
        if isinstance(got.error, (Skip, ValueError)):
            return Unused(str(got.error), failed=not isinstance(got.error, Skip))
        raise got.error
    planes, t, s = got
    try:
        validate_planes(planes, tuple(shape), n_channels)
    except Skip as exc:
        return Unused(str(exc))
    return Decoded(planes, t, s, pixel_digest(planes))


def decoded(items: Sequence[Item], *, layer, channels, shape: tuple[int, int], transfer: str | None = None,
            n_channels: int | None = None, crashed: Mapping[int, str] | None = None) -> Iterator[tuple[Item, Decoded | Unused]]:
    """``(item, Decoded or Unused)`` for every item, in order; the next render is decoded in a thread.

    ``shape``: the ``(H, W)`` every render must have; ``n_channels``: the
    channel count (``None``: any); ``crashed``: item index -> the reason of
    a file that killed a worker twice (not decoded again).

    Examples
    --------
    >>> items = [Item(0, "a", array=np.ones((2, 3, 3))), Item(1, "b", array=np.ones((2, 2, 3)))]
    >>> [(it.name, type(got).__name__) for it, got in decoded(items, layer=None, channels=None, shape=(2, 3))]
    [('a', 'Decoded'), ('b', 'Unused')]
    """
    import functools

    crashed = crashed or {}
    load = functools.partial(_load, layer=layer, channels=channels, transfer=transfer)
    got = prefetch(load, [it for it in items if it.index not in crashed])
    for it in items:
        if it.index in crashed:
            yield it, Unused(crashed[it.index])
            continue
        _, raw = next(got)
        yield it, _checked(raw, shape, n_channels)
