"""The chunk reduction: accumulators, chunk results, their merge and their cache form.

A chunk (consecutive renders, see :func:`ese_toolkit.chunks.chunk_bounds`)
is reduced sequentially by :func:`mean_chunk` (pass 1 without a reference)
or :func:`error_chunk` (the error pass) into a :class:`ChunkResult`: per-render
rows plus mergeable float64 accumulators. Results merge by :func:`merge` in
chunk order, so every backend gives the same bits.

Accumulated per chunk:

- ``pixels``: per-pixel moments of the renders (mean and M2, per channel);
- ``error``: per-pixel moments of the scalar error image ``e`` (mean and
  M2); ``mean_n e_n^2 = mean^2 + M2 / n`` gives SDpp, ``sum M2 / (n - 1)``
  the summed per-pixel error variance;
- ``power``: the sum of the (half) power spectra;
- per render: MSE, radial average, time, spp, a digest of the decoded pixels;
  per consecutive pair of used renders in the chunk, ``D_ab = sum (e_a - e_b)^2``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..arrayfile import read_arrays, write_arrays
from ..parallel import mark
from ..stats import Moments, ShiftedMoments
from ..color import COLOR_MODES, RELATIVE_FORMS
from .kernel import luminance_update, merge_into, pixel_digest, pixels_update, power_update, scalar_image, scalar_planes
from .read import Item, Skip, load_planes, reference_skip, validate_planes

__all__ = [
    "Chunk",
    "render_rows",
    "ChunkResult",
    "Sum",
    "Shifted",
    "merge",
    "merge_moments",
    "fold",
    "to_arrays",
    "from_arrays",
    "mean_chunk",
    "error_chunk",
    "STAGES",
    "accumulator_bytes",
]


@dataclass(frozen=True)
class Chunk:
    """Consecutive render items reduced as one unit of work."""

    items: tuple[Item, ...]


class Sum:
    """Count and float64 sum of equally shaped arrays (merged by addition)."""

    __slots__ = ("n", "total")

    def __init__(self) -> None:
        self.n = 0
        self.total: np.ndarray | None = None

    def add(self, x: np.ndarray) -> None:
        if self.total is None:
            self.total = np.array(x, dtype=np.float64)
        else:
            self.total += x
        self.n += 1

    def merge(self, other: Sum) -> None:
        if other.n == 0:
            return
        if self.total is None:
            self.total = other.total.copy()
        else:
            self.total += other.total
        self.n += other.n

    @property
    def mean(self) -> np.ndarray:
        return self.total / self.n


#: Per-chunk moments as sums about the chunk's first sample (``add``, ``slots`` for the fused kernels, ``moments()``):
#: the stream's one moments algorithm, :class:`ese_toolkit.moments.ShiftedMoments` (two moments here).
Shifted = ShiftedMoments


@dataclass
class ChunkResult:
    """What a chunk (or a merge of chunks) contributes: per-render rows and accumulators."""

    index: list[int] = field(default_factory=list)
    name: list[str] = field(default_factory=list)
    mse: list[float] = field(default_factory=list)
    radial: list[np.ndarray] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    spp: list[float] = field(default_factory=list)
    digest: list[str] = field(default_factory=list)
    pairs: list[tuple[int, int]] = field(default_factory=list)
    pair_sq_diff: list[float] = field(default_factory=list)
    skipped: list[tuple[int, str, str]] = field(default_factory=list)
    pixels: Moments = field(default_factory=Moments)
    error: Moments = field(default_factory=Moments)
    power: Sum = field(default_factory=Sum)
    riders: dict[str, Any] = field(default_factory=dict)


_LISTS = ("index", "name", "mse", "radial", "time_s", "spp", "digest", "pairs", "pair_sq_diff", "skipped")
_MOMENTS = ("pixels", "error")


def merge_moments(a: Moments, b: Moments) -> None:
    """Chan et al.'s pairwise merge of ``b`` into ``a``, in place (``b`` unchanged).

    The same operations, in the same order, as
    :meth:`ese_toolkit.stats.Moments.merge` (so the same bits), with two
    temporaries instead of six: the main process merges every chunk.
    """
    if b.n == 0:
        return
    if a.n == 0:
        a.n, a.mean, a.m2 = b.n, b.mean.copy(), b.m2.copy()
        return
    na, nb = a.n, b.n
    n = na + nb
    merge_into(a.mean, a.m2, b.mean, b.m2, na * nb / n, nb / n)
    a.n = n


def merge(acc: ChunkResult, r: ChunkResult) -> None:
    """Fold ``r`` into ``acc`` (lists concatenated, accumulators merged)."""
    for k in _LISTS:
        getattr(acc, k).extend(getattr(r, k))
    merge_moments(acc.pixels, r.pixels)
    merge_moments(acc.error, r.error)
    acc.power.merge(r.power)


def fold(results: Iterable[ChunkResult]) -> ChunkResult:
    """The merge of ``results`` in order."""
    acc = ChunkResult()
    for r in results:
        merge(acc, r)
    return acc


def accumulator_bytes(r: ChunkResult) -> int:
    """Bytes of the image-sized accumulators of one result (what a cache entry costs)."""
    arrays = [r.pixels.mean, r.pixels.m2, r.error.mean, r.error.m2, r.power.total]
    return sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))


def render_rows(r: Any, first: int) -> dict[str, np.ndarray]:
    """The per-render rows every pass's cache entry holds: positions relative to the chunk's ``first`` item, time, spp, digest, skips.

    ``r`` is any chunk result with ``index``, ``time_s``, ``spp``, ``digest``
    and ``skipped`` lists (this module's :class:`ChunkResult`, the gates' chunk).
    """
    return {
        "local": np.asarray([i - first for i in r.index], dtype=np.int64),
        "time_s": np.asarray(r.time_s, dtype=np.float64),
        "spp": np.asarray(r.spp, dtype=np.float64),
        "digest": np.asarray(r.digest, dtype=str),
        "skipped_local": np.asarray([i - first for i, _, _ in r.skipped], dtype=np.int64),
        "skipped_reason": np.asarray([w for _, _, w in r.skipped], dtype=str),
    }


def to_arrays(r: ChunkResult, chunk: Chunk) -> dict[str, np.ndarray]:
    """A chunk result as plain arrays for the cache (positions relative to the chunk)."""
    first = chunk.items[0].index
    d: dict[str, np.ndarray] = {
        **render_rows(r, first),
        "mse": np.asarray(r.mse, dtype=np.float64),
        "pairs_local": np.asarray(r.pairs, dtype=np.int64).reshape(-1, 2) - first,
        "pair_sq_diff": np.asarray(r.pair_sq_diff, dtype=np.float64),
    }
    if r.radial:
        d["radial"] = np.vstack(r.radial)
    d["power_n"] = np.asarray(r.power.n)
    if r.power.n:
        d["power_total"] = r.power.total
    for key in _MOMENTS:
        m = getattr(r, key)
        d[f"{key}_n"] = np.asarray(m.n)
        if m.n:
            d[f"{key}_mean"], d[f"{key}_m2"] = m.mean, m.m2
    return d


def from_arrays(d: Mapping[str, np.ndarray] | None, chunk: Chunk) -> ChunkResult | None:
    """The inverse of :func:`to_arrays`; ``None`` for a missing or damaged entry."""
    if d is None:
        return None
    try:
        r = _rows_from_arrays(d, chunk.items)
        r.power.n = int(d["power_n"])
        r.power.total = d["power_total"] if r.power.n else None
        for key in _MOMENTS:
            setattr(r, key, Moments.from_dict({"n": d[f"{key}_n"], "mean": d.get(f"{key}_mean"), "m2": d.get(f"{key}_m2")}))
    except (KeyError, IndexError, ValueError, TypeError):
        return None
    rows = {len(r.mse), len(r.radial), len(r.time_s), len(r.spp), len(r.digest)}
    if len(rows) != 1 or len(r.mse) not in (0, len(r.index)) or len(r.pairs) != len(r.pair_sq_diff):
        return None
    return r


def _rows_from_arrays(d: Mapping[str, np.ndarray], items: tuple[Item, ...]) -> ChunkResult:
    r = ChunkResult()
    first = items[0].index
    r.index = [items[int(i)].index for i in d["local"]]
    r.name = [items[int(i)].name for i in d["local"]]
    r.mse = [float(x) for x in d["mse"]]
    r.radial = list(np.array(d["radial"])) if "radial" in d else []  # a copy: never pin a mapped file
    r.time_s = [float(x) for x in d["time_s"]]
    r.spp = [float(x) for x in d["spp"]]
    r.digest = [str(x) for x in d["digest"]]
    r.pairs = [(int(a) + first, int(b) + first) for a, b in np.asarray(d["pairs_local"]).reshape(-1, 2)]
    r.pair_sq_diff = [float(x) for x in d["pair_sq_diff"]]
    r.skipped = [(items[int(i)].index, items[int(i)].name, str(w)) for i, w in zip(d["skipped_local"], d["skipped_reason"])]
    return r


def _usable(it: Item, res: ChunkResult, crashed: Mapping[int, str], *, layer, channels, shape, n_channels, transfer: str | None = None):
    """``(planes, time, spp)`` of one item, or ``None`` after recording why it is skipped."""
    if it.index in crashed:
        res.skipped.append((it.index, it.name, crashed[it.index]))
        return None
    mark(it.index)
    try:
        planes, t, spp = load_planes(it, layer=layer, channels=channels, transfer=transfer)
        validate_planes(planes, shape, n_channels)
    except Skip as s:
        res.skipped.append((it.index, it.name, str(s)))
        return None
    return planes, t, spp


def mean_chunk(chunk: Chunk, *, layer, channels, shape, n_channels, transfer: str | None = None, crashed: Mapping[int, str] | None = None,
               spill: str | None = None, spill_color: str = "luminance") -> ChunkResult:
    """Pass 1 (reference-less): accumulate the renders' pixel moments.

    ``spill``: a folder where the chunk's scalar images (``spill_color``,
    float64) and per-render rows are written, so the error pass reads them
    instead of decoding every file again (:func:`error_chunk`).
    """
    res = ChunkResult()
    pixels = Shifted()
    kept: dict[str, list[Any]] = {"y": [], "digest": [], "time_s": [], "spp": []}
    for it in chunk.items:
        got = _usable(it, res, crashed or {}, layer=layer, channels=channels, shape=shape, n_channels=n_channels, transfer=transfer)
        if got is None:
            continue
        res.index.append(it.index)
        res.name.append(it.name)
        planes, t, spp = got
        slots, first = pixels.slots(tuple(shape) + (len(planes),))
        pixels_update(planes, *slots, first=first)
        if spill is not None:
            kept["y"].append(scalar_planes(planes, spill_color))  # H x W x c float64
            kept["digest"].append(pixel_digest(planes))
            kept["time_s"].append(np.nan if t is None else float(t))
            kept["spp"].append(np.nan if spp is None else float(spp))
    res.pixels = pixels.moments()
    if spill is not None:
        write_arrays(_spill_path(spill, chunk), {
            "index": np.asarray(res.index, dtype=np.int64),
            **{f"y{k}": y for k, y in enumerate(kept["y"])},
            "digest": np.asarray(kept["digest"], dtype=str),
            "time_s": np.asarray(kept["time_s"], dtype=np.float64),
            "spp": np.asarray(kept["spp"], dtype=np.float64),
            "skipped_index": np.asarray([i for i, _, _ in res.skipped], dtype=np.int64),
            "skipped_reason": np.asarray([w for _, _, w in res.skipped], dtype=str),
        })
    return res


def _spill_path(folder: str, chunk: Chunk) -> str:
    return os.path.join(folder, f"scalar-{chunk.items[0].index}.arr")


class _ErrorPass:
    """One chunk's error-pass state: the moments, the power sum, two error-image buffers."""

    def __init__(self, *, ref_scalar: np.ndarray, color: str, relative: str | None, convention: str, accumulate_pixels: bool) -> None:
        self.ref, self.color, self.relative, self.convention = ref_scalar, color, relative, convention
        self.accumulate_pixels = accumulate_pixels
        self.pixels, self.error = Shifted(), Shifted()
        self.power: np.ndarray | None = None
        self.prev: np.ndarray | None = None
        self.spare: np.ndarray | None = None

    def add(self, planes: tuple[np.ndarray, ...]) -> tuple[float, float | None, np.ndarray]:
        """``(MSE, D with the previous render or None, radial average)`` of one render, accumulated."""
        weights = COLOR_MODES[self.color].weights  # a weighted-sum mode (luminance) is fused with its weights
        fused = weights is not None and not self.relative and len(planes) != 2
        if fused:
            e = self.spare if self.spare is not None else np.empty(self.ref.shape)
            err, efirst = self.error.slots(e.shape)
            pix, pfirst = self.pixels.slots(planes[0].shape + (len(planes),)) if self.accumulate_pixels else (None, False)
            e2, d2 = luminance_update(planes, self.ref, e, self.prev, err, efirst, pix, pfirst, weights=weights)
        else:
            px = planes[0][:, :, None] if len(planes) == 1 else np.stack(planes, axis=-1)
            e = scalar_image(px, self.color) - self.ref
            if self.relative:
                e = RELATIVE_FORMS[self.relative][1](e, self.ref)
            e2 = float(np.square(e).sum())
            d2 = None if self.prev is None else float(np.square(self.prev - e).sum())
            self.error.add(e)
            if self.accumulate_pixels:
                self.pixels.add(px)
        self.power, radial = power_update(e, self.power, convention=self.convention)
        had_prev = self.prev is not None
        self.spare, self.prev = self.prev, e
        return e2 / e.size, (d2 if had_prev else None), radial


def error_chunk(
    chunk: Chunk,
    *,
    layer,
    channels,
    shape,
    n_channels,
    ref_scalar: np.ndarray,
    color: str,
    relative: str | None,
    convention: str,
    accumulate_pixels: bool,
    transfer: str | None = None,
    crashed: Mapping[int, str] | None = None,
    spill: str | None = None,
    reference_digest: str | None = None,
    observe: Any = None,
) -> ChunkResult:
    """The error pass: per-render rows; pixel, error and power accumulators.

    ``reference_digest``: the reference's pixel digest; a render with it is
    the reference and is skipped (:func:`~.read.reference_skip`).

    ``spill``: the folder :func:`mean_chunk` wrote the scalar images to; a
    chunk found there is not decoded again (same numbers, bit for bit).

    ``observe``: an object fed every decoded render, ``observe.feed(item,
    planes, time, spp, digest)`` (before the reference-pixels skip), and
    every skipped one, ``observe.skip(item, reason)``: the riders of
    :mod:`.stages`, accumulators that share this decode. With it the
    renders are always decoded (``spill`` holds scalar images, not planes).
    """
    res = ChunkResult()
    run = _ErrorPass(ref_scalar=ref_scalar, color=color, relative=relative, convention=convention, accumulate_pixels=accumulate_pixels)
    rows = _from_spill(chunk, spill) if spill is not None and observe is None else None
    last: int | None = None
    for it in chunk.items:
        if rows is not None:
            got = rows.get(it.index)
            if isinstance(got, str):
                res.skipped.append((it.index, it.name, got))
                continue
            digest = got[3]
        else:
            got = _usable(it, res, crashed or {}, layer=layer, channels=channels, shape=shape, n_channels=n_channels, transfer=transfer)
            if got is None:
                if observe is not None:
                    observe.skip(it, res.skipped[-1][2])
                continue
            digest = pixel_digest(got[0])
            if observe is not None:
                observe.feed(it, *got, digest)
        if (why := reference_skip(digest, reference_digest)) is not None:
            res.skipped.append((it.index, it.name, why))
            continue
        planes, t, spp = got[:3]
        mse, d2, radial = run.add(planes)
        if d2 is not None:
            res.pairs.append((last, it.index))
            res.pair_sq_diff.append(d2)
        last = it.index
        res.index.append(it.index)
        res.name.append(it.name)
        res.mse.append(mse)
        res.radial.append(radial)
        res.time_s.append(np.nan if t is None else float(t))
        res.spp.append(np.nan if spp is None else float(spp))
        res.digest.append(digest)
    res.pixels = run.pixels.moments()
    res.error = run.error.moments()
    if run.power is not None:
        res.power.n, res.power.total = len(res.mse), run.power
    return res


def _from_spill(chunk: Chunk, folder: str) -> dict[int, Any] | None:
    """Item index -> ``(planes, time, spp, digest)`` or its skip reason, from pass 1's spill; ``None`` if there is none."""
    try:
        d = read_arrays(_spill_path(folder, chunk))
    except (OSError, ValueError):
        return None
    rows: dict[int, Any] = {int(i): str(w) for i, w in zip(d["skipped_index"], d["skipped_reason"])}
    for k, i in enumerate(d["index"]):
        y = d[f"y{k}"]
        planes = tuple(np.ascontiguousarray(y[:, :, c]) for c in range(y.shape[2]))
        t, spp = float(d["time_s"][k]), float(d["spp"][k])
        rows[int(i)] = (planes, None if np.isnan(t) else t, None if np.isnan(spp) else spp, str(d["digest"][k]))
    return rows


#: Pass name -> chunk reduction.
STAGES: dict[str, Callable[..., ChunkResult]] = {"mean": mean_chunk, "error": error_chunk}
