"""The bias gate's read pass on the shared runner: per-chunk moments at every tile level, merged in chunk order.

A chunk of renders (:func:`ese_toolkit.analysis.runner.chunks_of`) is read by
:func:`gate_chunk` through a :class:`~.accumulate.GateAccumulator` into a
:class:`GateChunk`: per tile size the moments with the third central moment
(the stream's one moments algorithm, :mod:`ese_toolkit.moments`: sums
shifted by the chunk's first render), per render its image mean, digest,
time and spp, the squared differences of consecutive renders, the extreme
values and the self-convergence accumulator against the reference.
:func:`merge_gate` folds chunk results in chunk order (Chan et al.'s and
Pébay's pairwise merge [1]_, in place in C; the pair that straddles two
chunks is measured from the first and last scalar image each chunk keeps),
so the numbers are the same bits for any worker count, with the cache or
without, and on Dask. The pass is the runner's ``"gates"`` stage
(:mod:`ese_toolkit.analysis.stages`): it gets the pool, Dask, the cache and
crash recovery of :func:`ese_toolkit.analyze`.

References
----------
.. [1] P. Pébay. Formulas for robust, one-pass parallel computation of
   covariances and arbitrary-order statistical moments. Sandia report
   SAND2008-6212, 2008.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..analysis.reduce import Chunk, render_rows
from .._validate import check_choice, check_positive_int
from ..analysis.stages import PassKind, register_pass
from ..color import COLOR_MODES
from ..stats import Moments
from .accumulate import GateAccumulator, GateChunk, merge_gate, sq_diff
from .pixel import PixelMoments

__all__ = ["GateAccumulator", "GateChunk", "gate_chunk", "merge_gate", "gate_to_arrays", "gate_from_arrays", "gate_bytes", "sq_diff",
           "gate_moments", "gate_state", "moments_of", "pixel_moments"]


def gate_chunk(chunk: Chunk, *, levels: Sequence[int], skewness: bool, color: str, layer, channels, shape: tuple[int, int],
               n_channels: int | None, transfer: str | None = None, reference: np.ndarray | None = None,
               reference_digest: str | None = None, crashed: Mapping[int, str] | None = None) -> GateChunk:
    """Read one chunk into a :class:`GateChunk` (the next render is decoded in a thread while one is reduced).

    ``n_channels``: the scalar image's channel count every render must give
    (``None``: any); ``reference``: the reference in the colour mode, for
    self-convergence; ``reference_digest``: a render with these pixels is
    the reference and is skipped; ``crashed``: items skipped for killing a
    worker. The renders come from the stream's decode stage
    (:func:`ese_toolkit.analysis.decoded.decoded`) into a
    :class:`~.accumulate.GateAccumulator`.
    """
    from ..analysis.decoded import Decoded, decoded

    acc = GateAccumulator(levels=levels, skewness=skewness, color=color, n_channels=n_channels, reference=reference,
                          reference_digest=reference_digest)
    for it, got in decoded(chunk.items, layer=layer, channels=channels, shape=shape, transfer=transfer, crashed=crashed):
        if isinstance(got, Decoded):
            acc.take(it, got.planes, digest=got.digest, time_s=got.time_s, spp=got.spp)
        else:
            acc.take(it, None, reason=got.reason)
    return acc.finish()


def _empty() -> GateChunk:
    return GateChunk()


def gate_bytes(r: GateChunk) -> int:
    """Bytes of the image-sized arrays of one result."""
    arrays = [a for m in r.levels.values() for a in (m.mean, m.m2, m.m3)] + [r.first, r.last]
    return sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))


def gate_to_arrays(r: GateChunk, chunk: Chunk) -> dict[str, np.ndarray]:
    """A chunk result as plain arrays for the cache (positions relative to the chunk)."""
    first = chunk.items[0].index
    d: dict[str, np.ndarray] = {
        **render_rows(r, first),
        "means": np.asarray(r.means, dtype=np.float64) if r.means else np.zeros((0, 1)),
        "d2": np.asarray(r.d2, dtype=np.float64),
        "lo_hi": np.asarray([r.lo, r.hi], dtype=np.float64),
        "levels": np.asarray(list(r.levels), dtype=np.int64),
        "third": np.asarray([m.third for m in r.levels.values()], dtype=bool),
    }
    if r.first is not None and first > 0:  # the first chunk's first render pairs with nothing: not shipped
        d["first"] = r.first
    if r.last is not None:
        d["last"] = r.last
    for k, m in r.levels.items():
        d[f"m{k}_n"] = np.asarray(m.n)
        if m.n:
            d[f"m{k}_mean"], d[f"m{k}_m2"] = m.mean, m.m2
            if m.third:
                d[f"m{k}_m3"] = m.m3
    if r.selfconv is not None:
        d.update(r.selfconv.to_arrays("sc_"))
    return d


def gate_from_arrays(d: Mapping[str, np.ndarray] | None, chunk: Chunk) -> GateChunk | None:
    """The inverse of :func:`gate_to_arrays`; ``None`` for a missing or damaged entry."""
    from ..rates.selfconv import accumulator_from_arrays

    if d is None:
        return None
    items, first = chunk.items, chunk.items[0].index
    try:
        r = GateChunk()
        r.index = [items[int(i)].index for i in d["local"]]
        r.name = [items[int(i)].name for i in d["local"]]
        r.time_s, r.spp = [float(x) for x in d["time_s"]], [float(x) for x in d["spp"]]
        r.digest = [str(x) for x in d["digest"]]
        r.means = list(np.array(d["means"]))
        r.skipped = [(items[int(i)].index, items[int(i)].name, str(w)) for i, w in zip(d["skipped_local"], d["skipped_reason"])]
        r.d2 = [float(x) for x in d["d2"]]
        r.lo, r.hi = (float(x) for x in d["lo_hi"])
        r.first, r.last = d.get("first"), d.get("last")
        if r.last is not None and r.first is None and first > 0:  # a first chunk's entry reused after a render was put before it
            return None
        for k, third in zip(d["levels"], d["third"]):
            m = Moments(third=bool(third))
            m.n = int(d[f"m{k}_n"])
            if m.n:
                m.mean, m.m2 = d[f"m{k}_mean"], d[f"m{k}_m2"]
                m.m3 = d[f"m{k}_m3"] if m.third else None
            r.levels[int(k)] = m
        r.selfconv = accumulator_from_arrays(d, prefix="sc_")
    except (KeyError, IndexError, ValueError, TypeError):
        return None
    if not (len(r.index) == len(r.digest) == len(r.means) == len(r.time_s)) or len(r.d2) != max(len(r.index) - 1, 0) or first < 0:
        return None
    return r


def gate_moments(items: Sequence[Any], *, info: dict[str, Any], found_reference: Any, shape: tuple[int, int] | None, color: str,
                 tile: int, also_tiles: Sequence[int], skewness: bool, layer, channels, transfer: str | None = None,
                 reference: np.ndarray | None = None, reference_digest: str | None = None, workers: int | None = 1, dask: Any = None,
                 cache_dir: Any = None, fresh: bool = False, progress: Any = False) -> Any:
    """The :class:`~.pixel.PixelMoments` of ``items`` from one ``"gates"`` pass of the stream (:func:`ese_toolkit.analysis.stream.run_stream`).

    ``shape``: ``(H, W)`` every render must have (``None``: the first
    readable render's); in ``"rgb"`` mode the channel count is the layout's
    (``channels``), else the first readable render's.

    Raises
    ------
    InputError
        Fewer than 2 usable renders.
    """
    from ..analysis.stream import run_stream

    state = gate_state(items, shape=shape, color=color, tile=tile, also_tiles=also_tiles, skewness=skewness, layer=layer, channels=channels,
                       transfer=transfer, reference=reference, reference_digest=reference_digest)
    total, _ = run_stream("gates", items, state, info=info, workers=workers, dask=dask, cache_dir=cache_dir, fresh=fresh, progress=progress)
    return moments_of(total, n_items=len(items), shape=state["shape"], tile=tile, color=color, skewness=skewness,
                      found_reference=found_reference, info=info)


def gate_state(items: Sequence[Any], *, shape: tuple[int, int] | None, color: str, tile: int, also_tiles: Sequence[int], skewness: bool,
               layer, channels, transfer: str | None = None, reference: np.ndarray | None = None,
               reference_digest: str | None = None) -> dict[str, Any]:
    """The options of :func:`gate_chunk` (the ``"gates"`` pass's state) for ``items``.

    ``levels``, ``skewness``, ``color``, ``n_channels``, ``reference`` and
    ``reference_digest`` are :class:`~.accumulate.GateAccumulator`'s
    arguments; ``shape`` (``None``: the first readable render's) and, in
    ``"rgb"`` mode without ``channels``, the channel count are probed from
    the first readable render.
    """
    from ..analysis.read import probe_shape

    n_ch = None
    per_channel = COLOR_MODES[color].per_channel  # every channel its own scalar: the count matters
    if items and (shape is None or (per_channel and channels is None)):
        probed, c = probe_shape(items, layer=layer, channels=channels, transfer=transfer)
        shape, n_ch = shape or probed, (c if per_channel else None)
    if per_channel and channels is not None:
        n_ch = len(channels)
    return {"levels": tuple(dict.fromkeys([tile, *also_tiles])), "skewness": skewness, "color": color, "layer": layer, "channels": channels,
            "shape": tuple(shape or (0, 0)), "n_channels": n_ch, "transfer": transfer, "reference": reference,
            "reference_digest": reference_digest}


def moments_of(total: GateChunk, *, n_items: int, shape: tuple[int, int], tile: int, color: str, skewness: bool, found_reference: Any,
               info: dict[str, Any]) -> Any:
    """The :class:`~.pixel.PixelMoments` of a merged :class:`GateChunk` (``n_items``: the renders given, for the message).

    Raises
    ------
    InputError
        Fewer than 2 usable renders.
    """
    from ..analysis.read import first_reasons
    from ..errors import InputError

    skipped = {i: (nm, why) for i, nm, why in total.skipped}
    if total.n < 2:
        raise InputError(f"need at least 2 usable renders; got {total.n} of {n_items}" + first_reasons(skipped))
    return _pixel_moments(total, shape=shape, tile=tile, color=color, skewness=skewness, found_reference=found_reference, info=info,
                          skipped=tuple(skipped[i] for i in sorted(skipped)))


def _pixel_moments(total: GateChunk, *, shape, tile: int, color: str, skewness: bool, found_reference: Any, info: dict[str, Any], skipped) -> Any:
    from ..rates import MIN_RENDERS_SELF

    pix = total.levels[tile]
    sc = total.selfconv
    return PixelMoments(
        n=pix.n, mean=pix.mean, variance=pix.variance, image_means=np.vstack(total.means), shape=(int(shape[0]), int(shape[1])), tile=tile,
        color=color, names=tuple(total.name), skipped=skipped, time_s=np.asarray(total.time_s), spp=np.asarray(total.spp),
        found_reference=found_reference, source=info, skewness=pix.skewness if skewness else None,
        by_tile={k: (a.mean, a.variance, a.skewness if skewness else None) for k, a in total.levels.items() if k != tile},
        min_value=total.lo, max_value=total.hi, digests=tuple(total.digest), pair_sq_diff=np.asarray(total.d2, dtype=np.float64),
        self_convergence=sc.result() if sc is not None and sc.n >= MIN_RENDERS_SELF else None,
    )


register_pass("gates", PassKind(gate_chunk, _empty, merge_gate, gate_to_arrays, gate_from_arrays, gate_bytes))


def pixel_moments(
    renders: Any,
    *,
    shape: tuple[int, int] | None = None,
    color: str = "luminance",
    tile: int | None = None,
    also_tiles: Sequence[int] = (),
    skewness: bool = False,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    progress: Any = False,
    reference: np.ndarray | None = None,
    transfer: str | None = None,
    not_render: Any = None,
    reference_digest: str | None = None,
    workers: int | None = 1,
    dask: Any = None,
    cache_dir: Any = None,
) -> PixelMoments:
    """Stream a render set once into per-pixel moments (renders are never all in memory).

    Files are read with the reader path of :func:`ese_toolkit.analysis.analyze`
    (:func:`ese_toolkit.analysis.read.load_planes`: one plane per channel, as
    decoded; the same skip reasons: unreadable, wrong size, NaN/Inf samples),
    in chunks merged in order (:mod:`.stream`).

    Parameters
    ----------
    renders
        A folder, glob, list of paths, ``N x H x W (x C)`` array or list of arrays.
    shape
        Expected ``(H, W)``; default: the first readable render's.
    color
        ``"luminance"`` or ``"rgb"``.
    tile
        Average each ``tile x tile`` block of each render first (``None``: 1).
    also_tiles
        More tile sizes to accumulate in the same pass (see :meth:`PixelMoments.at_tile`).
    skewness
        Also accumulate the third central moment (for the sample skewness).
    layer, channels
        What to read from each file.
    progress
        Show a progress bar.
    reference
        The reference in the colour mode (``H x W x c``), when known: the
        renders' self-convergence against it is measured in the same pass
        (:class:`ese_toolkit.rates.SelfConvergenceAccumulator`).
    transfer
        How 8-bit/sRGB files are decoded (:mod:`ese_toolkit.io.transfer`); ``None``: they are skipped.
    not_render, reference_digest
        The reference's path and pixel digest: a render at that path or with
        those pixels is the reference, and is skipped and named.
    workers, dask, cache_dir
        How the pass runs (:func:`ese_toolkit.analysis.stream.run_stream`):
        local processes (default 1: this process), Dask, a chunk cache. The
        numbers do not depend on them, bit for bit.

    Raises
    ------
    InputError
        Fewer than 2 usable renders.

    Examples
    --------
    >>> pm = pixel_moments(np.ones((3, 4, 6)), tile=2)
    >>> pm.n, pm.mean.shape, float(pm.variance.max())
    (3, (2, 3, 1), 0.0)
    """
    from ..analysis.read import items_and_reference

    check_choice("color", color, COLOR_MODES)
    k = 1 if tile is None else check_positive_int("tile", tile)
    channels = tuple(channels) if channels is not None else None
    items, found_ref, info = items_and_reference(renders, None, not_render=not_render)
    also = [check_positive_int("tile", t) for t in also_tiles]
    return gate_moments(items, info=info, found_reference=found_ref, shape=shape, color=color, tile=k, also_tiles=also, skewness=skewness,
                        layer=layer, channels=channels, transfer=transfer, reference=reference, reference_digest=reference_digest,
                        workers=workers, dask=dask, cache_dir=cache_dir, progress=progress)
