"""The per-render arithmetic of the bias gate's read loop and its per-chunk accumulator.

- :func:`tile_pyramid`: the ``k x k`` tile means of one render at every
  requested size, the sums at ``2k`` built from the ``2 x 2`` block sums at
  ``k`` (an image pyramid), so the full image is summed once, not once per
  level; edge tiles hold the pixels they have, as in :func:`.pixel.tile_means`
  (equal to it to rounding: only the order of the additions differs).
- :class:`GateAccumulator`: one chunk's accumulators, fed one decoded render
  at a time: per tile size the moments with the third central moment by the
  stream's one moments algorithm (:class:`~ese_toolkit.moments.ShiftedMoments`
  within the chunk: sums about the chunk's first render; merged between
  chunks by Chan's and Pébay's formulas [1]_, :func:`merge_gate`), the image
  means, extremes, pair differences and self-convergence. Its result is a
  :class:`GateChunk`.
- :func:`scalar_planes`: the one scalar image of a render or the reference
  (:func:`ese_toolkit.analysis.kernel.scalar_planes`).

References
----------
.. [1] P. Pébay. Formulas for robust, one-pass parallel computation of
   covariances and arbitrary-order statistical moments. Sandia report
   SAND2008-6212, 2008.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis.kernel import block_sums2, gates_level, scalar_planes  # scalar_planes: the one scalar kernel, re-exported for the gates
from ..moments import Moments, ShiftedMoments

__all__ = ["scalar_planes", "tile_sums", "tile_counts", "tile_pyramid", "sq_diff", "GateChunk", "GateAccumulator", "merge_gate"]


def tile_sums(a: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums over ``k x k`` tiles of ``H x W x c`` and the pixel count of each tile (edges hold fewer)."""
    h, w = a.shape[:2]
    rows, cols = np.arange(0, h, k), np.arange(0, w, k)
    s = np.add.reduceat(np.add.reduceat(a, rows, axis=0), cols, axis=1)
    return s, np.minimum(k, h - rows)[:, None] * np.minimum(k, w - cols)[None, :]


def tile_counts(shape: tuple[int, int], k: int) -> np.ndarray:
    """Pixels in each ``k x k`` tile of an ``H x W`` image (edge tiles hold fewer), as float64.

    Examples
    --------
    >>> tile_counts((3, 5), 2).tolist()
    [[4.0, 4.0, 2.0], [2.0, 2.0, 1.0]]
    """
    h, w = shape
    rows, cols = np.arange(0, h, k), np.arange(0, w, k)
    return (np.minimum(k, h - rows)[:, None] * np.minimum(k, w - cols)[None, :]).astype(np.float64)


def tile_pyramid(y: np.ndarray, sizes: Sequence[int], *, counts: dict[int, np.ndarray] | None = None,
                 known: dict[int, tuple[np.ndarray, np.ndarray]] | None = None) -> dict[int, np.ndarray]:
    """Tile means of ``H x W x c`` float64 ``y`` at every size in ``sizes`` (size 1: ``y`` itself).

    A size ``2k`` whose half ``k`` is also requested (or is 1) is summed from
    the ``2 x 2`` blocks of the sums at ``k`` (:func:`~ese_toolkit.analysis.kernel.block_sums2`);
    any other size is summed from the image (:func:`tile_sums`). ``counts``
    caches :func:`tile_counts` per size across renders of one shape;
    ``known``: size -> ``(sums, means)`` already computed (the fused pixel
    level's size 2, :func:`~ese_toolkit.analysis.kernel.gates_level`).

    Examples
    --------
    >>> y = np.arange(15.0).reshape(3, 5, 1)
    >>> t = tile_pyramid(y, (1, 2, 4))
    >>> t[2][:, :, 0].tolist()
    [[3.0, 5.0, 6.5], [10.5, 12.5, 14.0]]
    >>> t[4][:, :, 0].tolist()
    [[6.5, 9.0]]
    """
    counts = {} if counts is None else counts
    sums: dict[int, np.ndarray] = {1: y}
    out: dict[int, np.ndarray] = {}
    for k in sorted(set(sizes)):
        if k == 1:
            out[1] = y
            continue
        if known and k in known:
            sums[k], out[k] = known[k]
            continue
        if k % 2 == 0 and k // 2 in sums:
            sums[k] = block_sums2(sums[k // 2])
        else:
            sums[k] = tile_sums(y, k)[0]
        if k not in counts:
            counts[k] = tile_counts(y.shape[:2], k)
        out[k] = sums[k] / counts[k][:, :, None]
    return out


def sq_diff(a: np.ndarray, b: np.ndarray) -> float:
    """``sum (b - a)^2`` in one pass, without BLAS threads (the pair difference of :mod:`ese_toolkit.independence`)."""
    r = (b - a).reshape(-1)
    return float(np.einsum("i,i->", r, r))


@dataclass(eq=False)
class GateChunk:
    """What a chunk of renders (or a merge of chunks) contributes to the bias gate.

    Per used render (input order): ``index``, ``name``, ``time_s``, ``spp``,
    ``digest``, ``means`` (its whole-image mean per channel); ``skipped``:
    ``(index, name, reason)``; ``levels``: tile size -> :class:`Moments`;
    ``d2``: ``sum (y_b - y_a)^2`` of consecutive used renders; ``first`` and
    ``last``: the first and last used scalar images (for the pair across
    a chunk boundary); ``lo``/``hi``: extreme values; ``selfconv``: a
    :class:`~ese_toolkit.rates.SelfConvergenceAccumulator` or ``None``.
    """

    index: list[int] = field(default_factory=list)
    name: list[str] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    spp: list[float] = field(default_factory=list)
    digest: list[str] = field(default_factory=list)
    means: list[np.ndarray] = field(default_factory=list)
    skipped: list[tuple[int, str, str]] = field(default_factory=list)
    levels: dict[int, Moments] = field(default_factory=dict)
    d2: list[float] = field(default_factory=list)
    first: np.ndarray | None = None
    last: np.ndarray | None = None
    lo: float = float("inf")
    hi: float = float("-inf")
    selfconv: Any = None

    @property
    def n(self) -> int:
        return len(self.index)


class GateAccumulator:
    """The bias gate's accumulators over one chunk of renders, fed one decoded render at a time.

    What :func:`ese_toolkit.gates.stream.gate_chunk` does per render, for a
    chunk function that decodes each file once and feeds several
    accumulators (the analysis' error pass and this): :meth:`add` takes the
    planes as :func:`~ese_toolkit.analysis.read.load_planes` gives them
    (validated by :func:`~ese_toolkit.analysis.read.validate_planes`), or the
    scalar image already in the colour mode; :meth:`finish` gives the
    chunk's :class:`GateChunk`, which :func:`merge_gate` folds in chunk order
    (and :func:`ese_toolkit.gates.stream.gate_to_arrays` caches).

    Parameters
    ----------
    levels
        Tile sizes to accumulate (1: the pixels).
    skewness
        Also accumulate the third central moment.
    color
        ``"luminance"`` or ``"rgb"`` (:func:`scalar_planes`).
    n_channels
        The scalar image's channel count every render must give (``None``: any).
    reference
        The reference in the colour mode (``H x W x c`` float64), for the
        renders' self-convergence; ``None``: not measured.
    reference_digest
        A render with this pixel digest is the reference and is skipped.

    Examples
    --------
    >>> acc = GateAccumulator(levels=(1, 2), skewness=True, color="luminance")
    >>> for i, v in enumerate((1.0, 2.0, 6.0)):
    ...     _ = acc.add((np.full((2, 2), v),), index=i, name=f"r{i}", digest=str(i))
    >>> r = acc.finish()
    >>> r.n, r.levels[2].mean.ravel().tolist(), r.d2
    (3, [3.0], [4.0, 64.0])
    """

    def __init__(self, *, levels: Sequence[int], skewness: bool, color: str, n_channels: int | None = None,
                 reference: np.ndarray | None = None, reference_digest: str | None = None) -> None:
        from ..rates import SelfConvergenceAccumulator

        self.color, self.n_channels, self.reference_digest = color, n_channels, reference_digest
        self._res = GateChunk()
        self._levels = {int(k): ShiftedMoments(third=skewness) for k in dict.fromkeys(levels)}
        self._res.selfconv = None if reference is None else SelfConvergenceAccumulator(reference)
        self._counts: dict[int, np.ndarray] = {}
        self._done = False

    def scalar(self, planes: Sequence[np.ndarray] | np.ndarray, digest: str | None = None) -> np.ndarray:
        """One render in the colour mode (``H x W x c`` float64); raises ``Skip`` when it is not used.

        ``planes``: the decoded planes, or an ``H x W x c`` float64 scalar
        image (used as is, and kept as the chunk's first or last image: do
        not modify it afterwards). Skipped: the reference's pixels (``digest``),
        luminance of 2 planes, a channel count other than ``n_channels``.
        """
        from ..analysis.read import Skip, reference_skip

        if digest is not None and (why := reference_skip(digest, self.reference_digest)) is not None:
            raise Skip(why)
        if isinstance(planes, np.ndarray) and planes.ndim == 3:
            y = np.asarray(planes, dtype=np.float64)
        else:
            try:
                y = scalar_planes(tuple(planes), self.color)
            except ValueError as exc:  # luminance of a 2-channel image
                raise Skip(str(exc)) from None
        if self.n_channels is not None and y.shape[2] != self.n_channels:
            raise Skip(f"wrong channel count: {y.shape[2] if isinstance(planes, np.ndarray) else len(planes)}")
        return y

    def add(self, planes: Sequence[np.ndarray] | np.ndarray, *, index: int, name: str, digest: str, time_s: float | None = None,
            spp: float | None = None) -> np.ndarray:
        """Fold in one render; its scalar image (read it, do not modify it). Raises ``Skip`` as :meth:`scalar` does (nothing is added)."""
        if self._done:
            raise RuntimeError("GateAccumulator.add after finish()")
        y = self.scalar(planes, digest)
        res = self._res
        lo, hi = self._moments(y)
        res.means.append(y.mean(axis=(0, 1)))
        res.lo, res.hi = min(res.lo, lo), max(res.hi, hi)
        if res.last is not None:
            res.d2.append(sq_diff(res.last, y))
        else:
            res.first = y
        res.last = y
        if res.selfconv is not None and y.shape == res.selfconv.reference.shape:
            res.selfconv.add(y)
        for k, v in (("index", index), ("name", name), ("digest", digest), ("time_s", np.nan if time_s is None else float(time_s)),
                     ("spp", np.nan if spp is None else float(spp))):
            getattr(res, k).append(v)
        return y

    def _moments(self, y: np.ndarray) -> tuple[float, float]:
        """Every level's moments updated with ``y``; its extremes. The pixel level, its extremes and the 2 x 2 level's
        tile means in one pass when both levels are kept with the third moment (the same operations, same bits)."""
        lv, known = self._levels, None
        lo = hi = None
        if 1 in lv and 2 in lv and lv[1].third and y.dtype == np.float64 and y.flags.c_contiguous:
            if 2 not in self._counts:
                self._counts[2] = tile_counts(y.shape[:2], 2)
            slots, first = lv[1].slots(y.shape)
            lo, hi, s2, m2 = gates_level(y, slots, first, self._counts[2])
            known = {2: (s2, m2)}
        for k, tm in tile_pyramid(y, tuple(lv), counts=self._counts, known=known).items():
            if not (k == 1 and known):
                lv[k].add(tm)
        if lo is None:
            lo, hi = float(y.min()), float(y.max())
        return lo, hi

    def skip(self, index: int, name: str, reason: str) -> None:
        """Record a render left out (unreadable, wrong size, crashed a worker, ...)."""
        self._res.skipped.append((int(index), str(name), str(reason)))

    def take(self, item: Any, planes: Sequence[np.ndarray] | None, *, digest: str | None = None, time_s: float | None = None,
             spp: float | None = None, reason: str | None = None) -> np.ndarray | None:
        """:meth:`add` one decoded render of the stream (``item``: its ``index`` and ``name``), or :meth:`skip` it with ``reason``.

        A render this gate leaves out (the reference's pixels, a channel
        count, luminance of 2 planes) is recorded as skipped too. Returns its
        scalar image, or ``None`` when it was skipped.
        """
        from ..analysis.read import Skip

        if planes is None:
            self.skip(item.index, item.name, str(reason))
            return None
        try:
            return self.add(planes, index=item.index, name=item.name, digest=str(digest), time_s=time_s, spp=spp)
        except Skip as exc:
            self.skip(item.index, item.name, str(exc))
            return None

    def finish(self) -> GateChunk:
        """The chunk's result (skips in input order); the accumulator takes no more renders."""
        self._done = True
        self._res.levels = {k: m.moments() for k, m in self._levels.items()}
        self._res.skipped.sort()
        return self._res


_ROWS = ("index", "name", "time_s", "spp", "digest", "means", "skipped", "d2")


def merge_gate(acc: GateChunk, r: GateChunk) -> None:
    """Fold ``r`` (the next chunks) into ``acc`` in place; ``r``'s arrays may be kept, never modified."""
    if acc.last is not None and r.first is not None:
        acc.d2.append(sq_diff(acc.last, r.first))
    for k in _ROWS:
        getattr(acc, k).extend(getattr(r, k))
    if r.last is not None:  # r holds renders (its first may be left out: the first chunk's pairs with nothing)
        acc.first = r.first if acc.first is None and acc.last is None else acc.first
        acc.last = r.last
    for k, m in r.levels.items():
        acc.levels.setdefault(k, Moments(third=m.third)).merge(m)
    acc.lo, acc.hi = min(acc.lo, r.lo), max(acc.hi, r.hi)
    if r.selfconv is not None:
        if acc.selfconv is None:
            from ..rates import SelfConvergenceAccumulator

            acc.selfconv = SelfConvergenceAccumulator(np.zeros(r.selfconv.reference.shape))
        acc.selfconv.merge(r.selfconv)
