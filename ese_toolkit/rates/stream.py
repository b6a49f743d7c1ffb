"""Self-convergence as a pass of the render stream: one accumulator per chunk, merged in chunk order.

The runner's ``"selfconv"`` stage (:mod:`ese_toolkit.analysis.stages`):
:func:`selfconv_chunk` folds a chunk of renders into a
:class:`~.selfconv.SelfConvergenceAccumulator`; accumulators merge by binary
addition of their pending groups (:meth:`~.selfconv.SelfConvergenceAccumulator.merge`),
in chunk order, so :func:`self_convergence` gives the same bits on
one or two workers, with the cache or without, and on Dask, and gets crash
recovery (a file that kills a worker twice is skipped).

It also rides on the analysis' error pass (the ``"selfconv"`` rider of
:mod:`ese_toolkit.analysis.stages`): fed each render the analysis decodes,
against the analysis' own reference (``ref_scalar``), with the same
operations as :func:`selfconv_chunk` (so the same bits), and so
:func:`ese_toolkit.convergence` decodes its largest folder once.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..analysis.reduce import Chunk
from ..analysis.stages import PassKind, Rider, register_pass, register_rider
from ..parallel import mark
from .selfconv import SelfConvergence, SelfConvergenceAccumulator

__all__ = ["selfconv_chunk", "merge_selfconv", "selfconv_pass", "self_convergence", "SELFCONV_RIDER"]


def selfconv_chunk(chunk: Chunk, *, reference: np.ndarray, color: str, layer, channels, shape: tuple[int, int], n_channels: int | None,
                   transfer: str | None = None, crashed: Mapping[int, str] | None = None) -> SelfConvergenceAccumulator:
    """One chunk's renders (in the colour mode, against ``reference``) as an accumulator; unusable renders are left out."""
    from ..analysis.read import Skip, load_item, validate_pixels
    from ..color import to_scalar

    acc = SelfConvergenceAccumulator(reference)
    for it in chunk.items:
        if it.index in (crashed or {}):
            continue
        mark(it.index)
        try:
            px, _, _ = load_item(it, layer=layer, channels=channels, transfer=transfer)
            validate_pixels(px, tuple(shape), n_channels)
        except Skip:
            continue
        acc.add(to_scalar(px, color))
    return acc


def merge_selfconv(acc: SelfConvergenceAccumulator, r: SelfConvergenceAccumulator) -> None:
    """Fold ``r`` (the next chunks) into ``acc``; an empty ``acc`` takes ``r``'s shape."""
    if acc.n == 0 and not acc.group_mse and acc.reference.shape != r.reference.shape:
        acc.reference = np.zeros(r.reference.shape)
    acc.merge(r)


def _nbytes(acc: SelfConvergenceAccumulator) -> int:
    return sum(a.nbytes for a in acc.to_arrays().values())


def _from_arrays(d: Any, chunk: Chunk) -> SelfConvergenceAccumulator | None:
    try:
        return None if d is None else SelfConvergenceAccumulator.from_arrays(d)
    except (KeyError, ValueError, TypeError, IndexError):
        return None


def selfconv_pass(items: Any, reference: np.ndarray, *, info: dict[str, Any], color: str, layer, channels, transfer, shape, n_channels,
                  workers: int | None = None, dask: Any = None, cache_dir: Any = None, progress: Any = False) -> SelfConvergenceAccumulator:
    """The merged accumulator of ``items`` from one ``"selfconv"`` pass (:func:`ese_toolkit.analysis.stream.run_stream`)."""
    from ..analysis.stream import run_stream
    from ..spec import SelfConvPass

    spec = SelfConvPass(reference=reference, color=color, layer=layer, channels=channels, shape=tuple(shape), n_channels=n_channels,
                        transfer=transfer)
    acc, _ = run_stream("selfconv", items, spec, info=info, workers=workers, dask=dask, cache_dir=cache_dir, progress=progress,
                        description="self-convergence")
    return acc


def _ride_start(state: Any) -> tuple[SelfConvergenceAccumulator, str]:
    return SelfConvergenceAccumulator(state["ref_scalar"]), state["color"]


def _ride_feed(acc: tuple[SelfConvergenceAccumulator, str], item: Any, planes: tuple[np.ndarray, ...], t: Any, spp: Any, digest: str) -> None:
    """One decoded render, interleaved as :func:`~ese_toolkit.analysis.read.load_item` gives it, in the colour mode."""
    from ..color import to_scalar

    sc, color = acc
    px = planes[0][:, :, None] if len(planes) == 1 else np.stack(planes, axis=-1)
    try:
        y = to_scalar(px, color)
    except ValueError:  # luminance of 2 channels: the analysis skips it too
        return
    if y.shape == sc.reference.shape:  # another channel count: selfconv_chunk's validate_pixels skips it
        sc.add(y)


#: Self-convergence fed by the analysis' error pass (:class:`~ese_toolkit.analysis.stages.Riders`; ``Riders({"selfconv": {}})``).
SELFCONV_RIDER = Rider("selfconv", _ride_start, _ride_feed, lambda acc, item, why: None, lambda acc: acc[0])
register_rider("selfconv", SELFCONV_RIDER)

register_pass("selfconv", PassKind(selfconv_chunk, lambda: SelfConvergenceAccumulator(np.zeros((0,))), merge_selfconv,
                                   lambda acc, chunk: acc.to_arrays(), _from_arrays, _nbytes))


def self_convergence(
    renders: Any,
    reference: Any = None,
    *,
    color: str = "luminance",
    layer: str | None = None,
    channels: Any = None,
    confidence: float = 0.95,
    input_transfer: str | None = None,
    workers: int | None = None,
    dask: Any = None,
    cache_dir: Any = None,
    progress: Any = False,
    crop: Any = None,
) -> SelfConvergence:
    """Self-convergence of one render folder (or list of paths or arrays) against a reference, in one pass of the stream.

    Parameters
    ----------
    renders
        What :func:`ese_toolkit.analyze` reads.
    reference
        A path or an array; ``None``: the reference found beside the renders.
    color
        ``"luminance"`` or ``"rgb"`` (see :func:`ese_toolkit.color.to_scalar`).
    input_transfer
        How 8-bit or sRGB files are decoded (:mod:`ese_toolkit.io.transfer`); ``None``: they are refused.
    workers, dask, cache_dir, progress
        How the pass runs (:func:`ese_toolkit.analysis.stream.run_stream`, the
        ``"selfconv"`` stage of :mod:`.stream`): local processes (``None``: all
        cores), Dask, a chunk cache, a progress bar; the result does not depend on them, bit for bit.
    crop
        ``(x, y, w, h)``: the region every render and the reference is read of (:mod:`ese_toolkit.analysis.crop`).

    Raises
    ------
    InputError
        No reference (it estimates nothing without one), or fewer than
        :data:`MIN_RENDERS_SELF` usable renders.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> sc = self_convergence([rng.normal(1, 1, (16, 16)) for _ in range(32)], np.ones((16, 16)))
    >>> sc.verdict, [int(k) for k in sc.ks]
    ('consistent with 1/k', [1, 2, 4, 8])
    """
    from ..analysis.crop import check_crop, with_crop
    from ..analysis.read import items_and_reference, read_reference
    from ..color import COLOR_MODES, to_scalar
    from ..errors import InputError

    items, ref, info = items_and_reference(renders, reference)
    crop = check_crop(crop)
    items, cache_dir = with_crop(items, crop), (cache_dir if crop is None else None)
    if ref is None:
        raise InputError("self-convergence needs a reference (--reference, or reference.exr beside the renders): without one it estimates nothing")
    ref_px, _ = read_reference(ref, layer=layer, channels=channels, transfer=input_transfer, crop=crop)
    acc = selfconv_pass(items, to_scalar(ref_px, color), info=info, color=color, layer=layer, channels=channels, transfer=input_transfer,
                        shape=ref_px.shape[:2], n_channels=ref_px.shape[2] if COLOR_MODES[color].per_channel else None, workers=workers, dask=dask,
                        cache_dir=cache_dir, progress=progress)
    return acc.result(confidence=confidence)
