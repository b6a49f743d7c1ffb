"""The stream's one moments algorithm, in C (``_moments.c`` of the ``_kernels`` extension) with numpy fallbacks.

The per-sample update of the shifted-data sums (:func:`shifted_add`, with
the third power for the bias gate), their moments (:func:`shifted_moments`),
the in-place merge of two moment sets (:func:`merge_into`: Chan et al.'s, and
Pébay's for M3), and the bias gate's pixel level in one pass
(:func:`gates_level`; :func:`block_sums2`). The fallbacks perform the same
floating-point operations in the same order (``tests/test_kernel.py``); the
classes that use them are :class:`ese_toolkit.moments.ShiftedMoments` and
:class:`ese_toolkit.moments.Moments`. Re-exported by :mod:`.kernel`.

References
----------
.. [1] T. F. Chan, G. H. Golub, R. J. LeVeque. Algorithms for computing the
   sample variance: analysis and recommendations. The American
   Statistician 37(3), 1983.
.. [2] P. Pébay. Formulas for robust, one-pass parallel computation of
   covariances and arbitrary-order statistical moments. Sandia report
   SAND2008-6212, 2008.
"""

from __future__ import annotations

import numpy as np

__all__ = ["shifted_add", "shifted_step", "shifted_moments", "merge_into", "block_sums2", "gates_level", "FUSED"]

try:
    from . import _kernels
except ImportError:  # pragma: no cover - built with the package
    _kernels = None

#: Whether the C kernels are in use (else the numpy fallbacks, same bits).
FUSED = _kernels is not None


def _fused(fused: bool | None) -> bool:
    return FUSED if fused is None else bool(fused) and FUSED


def shifted_add(x: np.ndarray, k: np.ndarray, s: np.ndarray, q: np.ndarray, tmp: np.ndarray, *, c: np.ndarray | None = None,
                fused: bool | None = None) -> None:
    """``d = x - k; s += d; q += d^2`` (and ``c += d^3`` when ``c`` is given) in place (float64 ``k, s, q, c, tmp``; ``tmp`` is scratch).

    The shifted-data update of :class:`ese_toolkit.stats.ShiftedMoments`
    (``c``: the third-moment sum of the bias gate).

    Examples
    --------
    >>> k = np.zeros(3); s = np.zeros(3); q = np.zeros(3); c = np.zeros(3)
    >>> shifted_add(np.array([1.0, 2.0, 3.0]), k, s, q, np.empty(3), c=c); q.tolist(), c.tolist()
    ([1.0, 4.0, 9.0], [1.0, 8.0, 27.0])
    """
    use_c = _fused(fused)
    ok = c is None or (c.dtype == np.float64 and c.flags.c_contiguous)
    if use_c and ok and x.dtype in (np.float32, np.float64) and x.flags.c_contiguous and x.size == k.size:
        _kernels.shifted_add(x, k, s, q, x.itemsize, c)
        return
    np.subtract(x, k, out=tmp)
    s += tmp
    if c is None:
        np.multiply(tmp, tmp, out=tmp)
        q += tmp
        return
    d2 = np.multiply(tmp, tmp)
    q += d2
    np.multiply(d2, tmp, out=d2)
    c += d2


def shifted_step(x: np.ndarray, k: np.ndarray, s: np.ndarray, q: np.ndarray, first: bool, *, c: np.ndarray | None = None) -> None:
    """One sample into the shifted sums in numpy: ``first`` sets ``k = x`` and zero sums, later samples :func:`shifted_add`.

    The numpy fallbacks' step (the C kernels' ``shift_first`` and
    ``shift_add2``/``shift_add3``, the same operations); ``c``: the
    third-moment sum.

    Examples
    --------
    >>> k, s, q = np.empty(2), np.empty(2), np.empty(2)
    >>> shifted_step(np.array([1.0, 2.0]), k, s, q, True); shifted_step(np.array([3.0, 2.0]), k, s, q, False); q.tolist()
    [4.0, 0.0]
    """
    if first:
        k[...] = x
        s[...] = 0.0
        q[...] = 0.0
        if c is not None:
            c[...] = 0.0
    else:
        shifted_add(x, k, s, q, np.empty_like(k), c=c, fused=False)


def merge_into(mean_a: np.ndarray, m2_a: np.ndarray, mean_b: np.ndarray, m2_b: np.ndarray, c1: float, c2: float, *,
               third: tuple[np.ndarray, np.ndarray, int, int] | None = None, fused: bool | None = None) -> None:
    """Chan et al.'s merge in place: ``delta = mb - ma; m2a += m2b + delta^2 c1; ma += delta c2``.

    ``c1 = na nb / n``, ``c2 = nb / n``; the same operations in the same
    order as :func:`ese_toolkit.analysis.reduce.merge_moments`' numpy path.
    ``third``: ``(m3_a, m3_b, na, nb)``, the third central moments, merged
    first (Pébay [1]_: ``m3a += m3b + delta^3 na nb (na - nb) / n^2 + 3 delta
    (na m2b - nb m2a) / n``, with the old ``m2a``). One pass in C, no
    image-sized temporaries.

    References
    ----------
    .. [1] P. Pébay. Formulas for robust, one-pass parallel computation of
       covariances and arbitrary-order statistical moments. Sandia report
       SAND2008-6212, 2008.

    Examples
    --------
    >>> ma, m2a = np.array([1.0]), np.array([0.0])
    >>> merge_into(ma, m2a, np.array([3.0]), np.array([0.0]), 0.5, 0.5); ma.tolist(), m2a.tolist()
    ([2.0], [2.0])
    >>> ma, m2a, m3a = np.array([1.0]), np.array([0.0]), np.array([0.0])  # {1} and {2, 6}: {1, 2, 6}
    >>> merge_into(ma, m2a, np.array([4.0]), np.array([8.0]), 2 / 3, 2 / 3, third=(m3a, np.array([0.0]), 1, 2))
    >>> ma.tolist(), m2a.tolist(), m3a.tolist()
    ([3.0], [14.0], [18.0])
    """
    arrays = (mean_a, m2_a, mean_b, m2_b) + (() if third is None else third[:2])
    if _fused(fused) and all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
        if third is None:
            _kernels.merge_moments(mean_a, m2_a, mean_b, m2_b, float(c1), float(c2))
        else:
            _kernels.merge_moments(mean_a, m2_a, mean_b, m2_b, float(c1), float(c2), third[0], third[1], float(third[2]), float(third[3]))
        return
    delta = mean_b - mean_a
    if third is not None:
        _merge_third(delta, m2_a, m2_b, *third)
    m2_a += m2_b
    d2 = np.multiply(delta, delta)
    d2 *= c1
    m2_a += d2
    np.multiply(delta, c2, out=delta)
    mean_a += delta


def _merge_third(delta: np.ndarray, m2_a: np.ndarray, m2_b: np.ndarray, m3_a: np.ndarray, m3_b: np.ndarray, na: int, nb: int) -> None:
    """The numpy path of Pébay's third-moment merge (the C kernel's operations, in its order), before ``m2_a`` changes."""
    na, nb = float(na), float(nb)
    n = na + nb
    c3 = (na * nb * (na - nb)) / (n * n)
    m3 = m3_a + m3_b
    d3 = np.multiply(delta, delta)
    d3 *= delta
    d3 *= c3
    m3 += d3
    e = np.multiply(3.0, delta)
    e *= na * m2_b - nb * m2_a
    e /= n
    m3 += e
    m3_a[...] = m3


def shifted_moments(k: np.ndarray, s: np.ndarray, q: np.ndarray, n: int, *, c: np.ndarray | None = None,
                    fused: bool | None = None) -> tuple[np.ndarray, ...]:
    """``(mean, M2)`` from shifted-data sums: ``mean = k + s / n``, ``M2 = max(q - s^2 / n, 0)``; ``(mean, M2, M3)`` with ``c``.

    ``M3 = c - (s / n) (3 q - 2 s^2 / n)``: the third central moment of the
    data from the sums of ``d``, ``d^2``, ``d^3`` (exactly 0 for constant data).

    Examples
    --------
    >>> m, m2 = shifted_moments(np.array([1.0]), np.array([3.0]), np.array([5.0]), 2)
    >>> m.tolist(), m2.tolist()
    ([2.5], [0.5])
    >>> [x.tolist() for x in shifted_moments(np.array([1.0]), np.array([6.0]), np.array([26.0]), 3, c=np.array([126.0]))]  # 1, 2, 6
    [[3.0], [14.0], [18.0]]
    """
    arrays = (k, s, q) + (() if c is None else (c,))
    if _fused(fused) and all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
        mean, m2 = np.empty_like(k), np.empty_like(k)
        if c is None:
            _kernels.shifted_moments(k, s, q, float(n), mean, m2)
            return mean, m2
        m3 = np.empty_like(k)
        _kernels.shifted_moments(k, s, q, float(n), mean, m2, c, m3)
        return mean, m2, m3
    t = s * s / n
    out = (k + s / n, np.maximum(q - t, 0.0))
    if c is None:
        return out
    return out + (c - (s / n) * (3.0 * q - 2.0 * t),)


def block_sums2(s: np.ndarray) -> np.ndarray:
    """Sums of the ``2 x 2`` blocks of ``h x w x c``, rows first then columns (a last odd row or column is its own block).

    Examples
    --------
    >>> block_sums2(np.arange(15.0).reshape(3, 5, 1))[:, :, 0].tolist()
    [[12.0, 20.0, 13.0], [21.0, 25.0, 14.0]]
    """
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


def gates_level(y: np.ndarray, slots: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], first: bool, counts2: np.ndarray, *,
                fused: bool | None = None) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The bias gate's pixel level of one render in one pass: ``(min, max, 2 x 2 block sums, their means)``.

    ``y``: the scalar image (``H x W x c`` float64); ``slots``: the pixel
    level's shifted sums ``(k, s, q, c)`` (:meth:`ese_toolkit.moments.ShiftedMoments.slots`),
    updated in place (``first``: ``k = y``, sums 0); ``counts2``: the pixels
    per ``2 x 2`` block (``ceil(H/2) x ceil(W/2)``). The same operations as
    :func:`shifted_add`, :func:`block_sums2` and a division, in one C pass.

    Examples
    --------
    >>> y = np.arange(6.0).reshape(2, 3, 1); k, s, q, c = (np.empty_like(y) for _ in range(4))
    >>> lo, hi, s2, m2 = gates_level(y, (k, s, q, c), True, np.array([[4.0, 2.0]]))
    >>> lo, hi, s2[:, :, 0].tolist(), m2[:, :, 0].tolist()
    (0.0, 5.0, [[8.0, 7.0]], [[2.0, 3.5]])
    """
    k, s, q, c = slots
    h, w = y.shape[:2]
    nc = y.shape[2] if y.ndim == 3 else 1
    sums2 = np.empty(((h + 1) // 2, (w + 1) // 2) + y.shape[2:])
    mean2 = np.empty_like(sums2)
    arrays = (y, k, s, q, c, counts2)
    if _fused(fused) and all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
        lo, hi = _kernels.gates_level(y, h, w, nc, k, s, q, c, bool(first), sums2, counts2, mean2)
        return lo, hi, sums2, mean2
    shifted_step(y, k, s, q, first, c=c)
    sums2[...] = block_sums2(y)
    np.divide(sums2, counts2.reshape(counts2.shape + (1,) * (y.ndim - 2)), out=mean2)
    return float(y.min()), float(y.max()), sums2, mean2
