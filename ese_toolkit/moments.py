"""The one moments algorithm of the stream: shifted sums within a chunk, Chan's and Pébay's merge between chunks.

:class:`ShiftedMoments` accumulates one chunk's samples as sums about its
first sample (the shifted-data algorithm [2]_; constant data give exactly
zero moments), optionally with the third power for the bias gate's skewness;
:meth:`ShiftedMoments.moments` turns them into the mergeable :class:`Moments`
(mean, M2, M3 in float64), which merge in place by Chan et al.'s pairwise
formula [2]_ and Pébay's for M3 [3]_. The arithmetic is one C module
(``ese_toolkit/analysis/_moments.c`` of the ``_kernels`` extension, wrapped by :mod:`ese_toolkit.analysis.moments_kernel`:
:func:`~ese_toolkit.analysis.moments_kernel.shifted_add`,
:func:`~ese_toolkit.analysis.moments_kernel.shifted_moments`,
:func:`~ese_toolkit.analysis.moments_kernel.merge_into`), with numpy fallbacks that
perform the same operations in the same order. The analysis (per-pixel and
error moments) and the bias gate (its tile pyramid) both use it, so chunks
computed by separate processes or Dask workers merged in a fixed order give
the same bits.

References
----------
.. [1] B. P. Welford. Note on a method for calculating corrected sums of
   squares and products. Technometrics 4(3), 1962.
.. [2] T. F. Chan, G. H. Golub, R. J. LeVeque. Algorithms for computing the
   sample variance: analysis and recommendations. The American
   Statistician 37(3), 1983; Updating formulae and a pairwise algorithm for
   computing sample variances. COMPSTAT 1982.
.. [3] P. Pébay. Formulas for robust, one-pass parallel computation of
   covariances and arbitrary-order statistical moments. Sandia report
   SAND2008-6212, 2008.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Moments", "ShiftedMoments"]


class Moments:
    """Mergeable mean and variance (and optionally the third central moment) of equally shaped arrays, in float64.

    The merged form of the stream's one moments algorithm: a chunk's
    samples are summed about a sample (:class:`ShiftedMoments`), and these
    merge by Chan et al.'s pairwise formula [2]_ (with Pébay's for the third
    central moment [3]_, ``third=True``, for the sample skewness), in place
    and in one pass (:func:`ese_toolkit.analysis.moments_kernel.merge_into`, C).
    :meth:`add` merges one sample (Welford's update [1]_ is its special case).

    Examples
    --------
    >>> a, b = Moments(), Moments()
    >>> for x in (1.0, 2.0): a.add(np.array(x))
    >>> for x in (3.0, 4.0, 5.0): b.add(np.array(x))
    >>> a.merge(b)
    >>> a.n, float(a.mean), float(a.variance)
    (5, 3.0, 2.5)
    """

    __slots__ = ("n", "mean", "m2", "m3", "third")

    def __init__(self, *, third: bool = False) -> None:
        self.n = 0
        self.third = bool(third)
        self.mean: np.ndarray | None = None
        self.m2: np.ndarray | None = None
        self.m3: np.ndarray | None = None

    def add(self, x: np.ndarray) -> None:
        """Merge one sample (Chan's merge with ``n_b = 1``: Welford's update)."""
        x = np.asarray(x, dtype=np.float64)
        if self.mean is None:
            self.n = 1
            self.mean = x.copy()
            self.m2 = np.zeros_like(self.mean)
            if self.third:
                self.m3 = np.zeros_like(self.mean)
            return
        if x.shape != self.mean.shape:
            raise ValueError(f"expected shape {self.mean.shape}; got {x.shape}")
        one = Moments(third=self.third)
        one.n, one.mean, one.m2 = 1, x, np.zeros_like(x)
        one.m3 = np.zeros_like(x) if self.third else None
        self.merge(one)

    def merge(self, other: Moments) -> None:
        """Chan et al.'s (and Pébay's) pairwise combination, in place; ``other`` is left unchanged.

        The first merge into an empty accumulator copies ``other``'s arrays;
        later ones update this accumulator's own arrays in one C pass, without
        image-sized temporaries.
        """
        from .analysis.moments_kernel import merge_into

        if other.n == 0:
            return
        if self.third and not other.third:
            raise ValueError("cannot merge moments without a third moment into ones with it")
        if self.n == 0:
            self.n, self.mean, self.m2 = other.n, _owned(other.mean, copy=True), _owned(other.m2, copy=True)
            self.m3 = _owned(other.m3, copy=True) if self.third else None
            return
        if other.mean.shape != self.mean.shape:
            raise ValueError(f"cannot merge shape {other.mean.shape} into {self.mean.shape}")
        self.mean, self.m2 = _owned(self.mean), _owned(self.m2)
        na, nb = self.n, other.n
        n = na + nb
        third = None
        if self.third:
            self.m3 = _owned(self.m3)
            third = (self.m3, other.m3, na, nb)
        merge_into(self.mean, self.m2, other.mean, other.m2, na * nb / n, nb / n, third=third)
        self.n = n

    @property
    def variance(self) -> np.ndarray:
        """Sample variance (N-1 denominator); NaN for fewer than 2 samples."""
        if self.n < 2:
            return np.full_like(self.mean, np.nan) if self.mean is not None else np.array(np.nan)
        return self.m2 / (self.n - 1)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.variance)

    @property
    def skewness(self) -> np.ndarray:
        """Adjusted Fisher-Pearson sample skewness ``G1`` (as ``scipy.stats.skew(bias=False)``); NaN where the variance is 0."""
        if not self.third:
            raise ValueError("skewness needs Moments(third=True)")
        n = self.n
        if n < 3:
            return np.full_like(self.mean, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            g1 = np.sqrt(n) * self.m3 / self.m2**1.5
            return np.where(self.m2 > 0, g1 * np.sqrt(n * (n - 1)) / (n - 2), np.nan)

    def to_dict(self) -> dict[str, np.ndarray]:
        d = {"n": np.array(self.n), "mean": self.mean, "m2": self.m2}
        if self.third:
            d["m3"] = self.m3
        return d

    @classmethod
    def from_dict(cls, d: dict[str, np.ndarray]) -> Moments:
        m = cls(third="m3" in d)
        m.n = int(d["n"])
        m.mean = None if m.n == 0 else np.asarray(d["mean"], dtype=np.float64)
        m.m2 = None if m.n == 0 else np.asarray(d["m2"], dtype=np.float64)
        if m.third and m.n:
            m.m3 = np.asarray(d["m3"], dtype=np.float64)
        return m


def _owned(a: np.ndarray, *, copy: bool = False) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array this accumulator may update in place (a copy when asked or needed)."""
    if copy or a.dtype != np.float64 or not a.flags.c_contiguous or not a.flags.writeable:
        return np.array(a, dtype=np.float64, order="C")
    return a


class ShiftedMoments:
    """One chunk's moments as sums of the samples shifted by the first one, then :class:`Moments`.

    ``d = x - K``: ``mean = K + sum(d) / n``, ``M2 = sum(d^2) - sum(d)^2 / n``
    and (``third=True``) ``M3 = sum(d^3) - (sum(d) / n) (3 sum(d^2) - 2
    sum(d)^2 / n)`` (:func:`ese_toolkit.analysis.moments_kernel.shifted_moments`).
    Shifting by a sample keeps the subtraction benign (the shifted-data
    algorithm [2]_) and gives exactly zero moments for constant data, at a
    third of Welford's per-sample cost; one C pass per sample
    (:func:`~ese_toolkit.analysis.moments_kernel.shifted_add`). The analysis'
    per-pixel and error moments and the bias gate's tile pyramid use it;
    chunks merge as :class:`Moments` (:meth:`Moments.merge`).

    Examples
    --------
    >>> s = ShiftedMoments(third=True)
    >>> for x in (1.0, 2.0, 6.0): s.add(np.array([x]))
    >>> m = s.moments()
    >>> float(m.mean[0]), float(m.variance[0]), float(m.m3[0])
    (3.0, 7.0, 18.0)
    """

    __slots__ = ("n", "third", "k", "s", "q", "c", "tmp")

    def __init__(self, *, third: bool = False) -> None:
        self.n = 0
        self.third = bool(third)
        self.k = self.s = self.q = self.c = self.tmp = None

    def add(self, x: np.ndarray) -> None:
        """Fold in one sample (float32 or float64, the shape of the first)."""
        from .analysis.moments_kernel import shifted_add

        if self.k is None:
            self.k = np.array(x, dtype=np.float64)
            self.s = np.zeros_like(self.k)
            self.q = np.zeros_like(self.k)
            self.c = np.zeros_like(self.k) if self.third else None
        else:
            if np.shape(x) != self.k.shape:
                raise ValueError(f"expected shape {self.k.shape}; got {np.shape(x)}")
            if self.tmp is None:
                self.tmp = np.empty_like(self.k)
            shifted_add(x, self.k, self.s, self.q, self.tmp, c=self.c)
        self.n += 1

    def slots(self, shape: tuple[int, ...]) -> tuple[tuple[np.ndarray, ...], bool]:
        """``((k, s, q), first)`` (``(k, s, q, c)`` with the third moment) for one more sample that a fused kernel adds in place (counted now)."""
        first = self.k is None
        if first:
            self.k, self.s, self.q = np.empty(shape), np.empty(shape), np.empty(shape)
            self.c = np.empty(shape) if self.third else None
        elif tuple(shape) != self.k.shape:
            raise ValueError(f"expected shape {self.k.shape}; got {tuple(shape)}")
        self.n += 1
        return ((self.k, self.s, self.q, self.c) if self.third else (self.k, self.s, self.q)), first

    def moments(self) -> Moments:
        """The merged form (a new :class:`Moments`; empty when no sample was added)."""
        from .analysis.moments_kernel import shifted_moments

        m = Moments(third=self.third)
        if self.n:
            m.n = self.n
            got = shifted_moments(self.k, self.s, self.q, self.n, c=self.c)
            m.mean, m.m2 = got[0], got[1]
            m.m3 = got[2] if self.third else None
        return m
