"""The per-render arithmetic of the bias gate's read loop: tile means at every level and the moment update.

- :func:`tile_pyramid`: the ``k x k`` tile means of one render at every
  requested size, the sums at ``2k`` built from the ``2 x 2`` block sums at
  ``k`` (an image pyramid), so the full image is summed once, not once per
  level; edge tiles hold the pixels they have, as in :func:`.pixel.tile_means`
  (equal to it to rounding: only the order of the additions differs).
- :func:`moments_add`: one Welford update with the third central moment
  (Pébay [1]_) of a :class:`~ese_toolkit.stats.Moments`, in one pass over
  memory by a small C kernel (``_gates.c``) that performs the same
  floating-point operations in the same order as :meth:`Moments.add`
  (bit-identical; ``tests/gates/test_accumulate.py``), which is the fallback.

References
----------
.. [1] P. Pébay. Formulas for robust, one-pass parallel computation of
   covariances and arbitrary-order statistical moments. Sandia report
   SAND2008-6212, 2008.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..stats import Moments

__all__ = ["FUSED", "scalar_planes", "tile_sums", "tile_counts", "tile_pyramid", "moments_add"]

try:
    from . import _gates
except ImportError:  # pragma: no cover - built with the package
    _gates = None

#: Whether the fused C moment update is in use (else :meth:`Moments.add`, same bits).
FUSED = _gates is not None


def scalar_planes(planes: Sequence[np.ndarray], color: str) -> np.ndarray:
    """One render's ``H x W`` channel planes in the colour mode, as float64 ``H x W x c``.

    ``"luminance"``: :func:`ese_toolkit.analysis.kernel.luminance` (the
    analysis' operations, ``c = 1``; in one pass by the C kernel when the
    planes are contiguous float32 or float64, same bits); ``"rgb"``: every
    plane (``c = C``).

    Raises
    ------
    ValueError
        Luminance of 2 planes.

    Examples
    --------
    >>> scalar_planes((np.ones((1, 2), np.float32),) * 3, "luminance").shape
    (1, 2, 1)
    """
    if color == "luminance":
        from ..analysis.kernel import luminance

        if len(planes) == 2:
            raise ValueError("luminance needs 1 or >= 3 channels; got 2")
        return luminance(tuple(planes[:3]) if len(planes) >= 3 else tuple(planes))[:, :, None]
    return np.stack([np.asarray(p, dtype=np.float64) for p in planes], axis=-1)


def _block2(s: np.ndarray) -> np.ndarray:
    """Sums of the ``2 x 2`` blocks of ``h x w x c`` (a last odd row or column is its own block)."""
    h, w = s.shape[:2]
    he, we = h - h % 2, w - w % 2
    rows = np.empty(((h + 1) // 2, w) + s.shape[2:])
    np.add(s[0:he:2], s[1:he:2], out=rows[: he // 2])
    if h % 2:
        rows[-1] = s[-1]
    out = np.empty(((h + 1) // 2, (w + 1) // 2) + s.shape[2:])
    np.add(rows[:, 0:we:2], rows[:, 1:we:2], out=out[:, : we // 2])
    if w % 2:
        out[:, -1] = rows[:, -1]
    return out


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


def tile_pyramid(y: np.ndarray, sizes: Sequence[int], *, counts: dict[int, np.ndarray] | None = None) -> dict[int, np.ndarray]:
    """Tile means of ``H x W x c`` float64 ``y`` at every size in ``sizes`` (size 1: ``y`` itself).

    A size ``2k`` whose half ``k`` is also requested (or is 1) is summed from
    the ``2 x 2`` blocks of the sums at ``k``; any other size is summed from
    the image (:func:`tile_sums`). ``counts`` caches
    :func:`tile_counts` per size across renders of one shape.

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
        if k % 2 == 0 and k // 2 in sums:
            sums[k] = _block2(sums[k // 2])
        else:
            sums[k] = tile_sums(y, k)[0]
        if k not in counts:
            counts[k] = tile_counts(y.shape[:2], k)
        out[k] = sums[k] / counts[k][:, :, None]
    return out


def moments_add(acc: Moments, x: np.ndarray, *, fused: bool | None = None) -> None:
    """Fold float64 ``x`` into ``acc`` (as ``acc.add(x)``, bit for bit), in one pass when the C kernel is built.

    ``fused``: ``None`` (default) uses the kernel when built; ``False`` always
    :meth:`Moments.add`.

    Examples
    --------
    >>> a, b = Moments(third=True), Moments(third=True)
    >>> for v in (1.0, 2.0, 6.0):
    ...     moments_add(a, np.array([v])); b.add(np.array([v]))
    >>> bool(a.m3[0] == b.m3[0]), float(a.skewness[0]) > 0
    (True, True)
    """
    use = FUSED if fused is None else bool(fused) and FUSED
    if (
        not use
        or acc.mean is None
        or not isinstance(x, np.ndarray)
        or x.dtype != np.float64
        or x.shape != acc.mean.shape
        or not x.flags.c_contiguous
        or not acc.mean.flags.c_contiguous
    ):
        acc.add(x)
        return
    _gates.welford(x, acc.mean, acc.m2, acc.m3 if acc.third else None, acc.n + 1)
    acc.n += 1
