r"""When can a t-test on N skewed Monte Carlo estimates be trusted at a given z? (the skewness screen)

For the mean of ``N`` values with skewness ``g``, the one-sided tail of the
studentized mean at ``z`` has the Edgeworth expansion (Hall 1983 [1]_)

.. math:: P(T \le -z) \approx \Phi(-z) + \frac{g}{6\sqrt N}(2z^2 + 1)\,\varphi(z),

so its *relative* error is about ``g / (6 sqrt N) (2 z^2 + 1) z``
(:func:`tail_factor`). At the Šidák levels of a per-pixel test (``z`` about
4.5) that is ``31 g / sqrt N``: a skewed pixel needs thousands of renders.
Averaging ``k x k`` independent pixels divides the skewness by ``k`` and
reduces the number of tests, hence ``z``; the screen keeps an element when
``|g| / sqrt(N) * tail_factor(z) <= SKEW_RHO``.

The skewness is never the element's own sample skewness alone: an element
whose N values happened to miss the rare bright tail looks unskewed and
carries a large negative t, which is exactly the false alarm to avoid.
:func:`pooled_skewness` pools over an enclosing block of elements (tile
cumulants: the third cumulant and variance of independent values add), where
the neighbours did sample the tail.

Pooling alone underestimates a tail that lives in a few pixels (a point
light's glossy path, a silhouette at 1 spp): averaged over a block of 256
pixels, one pixel's skewness of 5 is 0.02, and a block edge can separate a
pixel from the neighbours that did catch its tail. So the default rule
(:data:`DEFAULT_RULE`, ``"pooled+tail"``) also bounds each element's
skewness below by the largest *own* sample skewness in a window centred on
it (:func:`neighbourhood_tail`), less the largest such value that normal
noise reaches in that window with chance :data:`TAIL_Q`: a neighbour that
caught a rare bright sample (own skewness near its maximum ``sqrt(N)``)
marks the elements around it untestable at that level, which missed the
same kind of tail with high probability. The rules are a small registry,
:data:`SKEW_RULES`, chosen by name with ``check(screen="pooled")`` (as
``benchmarks/calibrate_suite.py`` does to compare them on the same renders).

References
----------
.. [1] P. Hall. Inverting an Edgeworth expansion. Annals of Statistics 11(2),
   1983; N. J. Johnson. Modified t tests and confidence intervals for
   asymmetrical populations. JASA 73(363), 1978.
.. [2] D. D. Boos, J. M. Hughes-Oliver. How large does n have to be for Z and
   t intervals? The American Statistician 54(2), 2000.
.. [3] R. B. D'Agostino. Transformation to normality of the null distribution
   of g1. Biometrika 57(3), 1970.
"""

from __future__ import annotations

import math

import numpy as np

from .accumulate import tile_sums
from .threads import THREADS, run_all

__all__ = [
    "SKEW_RHO",
    "POOL",
    "TAIL_Q",
    "SKEW_RULES",
    "DEFAULT_RULE",
    "tail_factor",
    "z_for",
    "PixelCumulants",
    "pooled_skewness",
    "neighbourhood_tail",
    "window_max",
    "normal_skewness_max",
    "shrink",
    "skew_testable",
    "renders_needed",
]

#: Largest tolerated first-order relative error of the t-test's tail (calibrated
#: by ``benchmarks/calibrate_gates.py``; see docs/ci.md).
SKEW_RHO = 1.0
#: Side, in pixels, of the neighbourhood the skewness is pooled over (at least the tile itself).
POOL = 16
#: Chance that a window of elements with normal noise raises :func:`neighbourhood_tail` above 0.
TAIL_Q = 0.01
#: Rule name -> description: how an element's skewness for the screen is estimated.
SKEW_RULES: dict[str, str] = {
    "pooled": "the skewness pooled over the element's enclosing POOL x POOL-pixel block (pixel cumulants, elements' own)",
    "pooled+tail": "the pooled skewness, bounded below by the largest own skewness in a centred window less its normal-noise level",
}
#: The rule :func:`pooled_skewness` applies unless told (``check(screen=True)``).
DEFAULT_RULE = "pooled+tail"
#: Pixels from which :class:`PixelCumulants` is computed in row ranges on :data:`~.threads.THREADS` threads.
_SPLIT_ELEMENTS = 200_000


def tail_factor(z: float) -> float:
    """``z (2 z^2 + 1) / 6``: the relative tail error of a t-test at ``z`` per unit ``g / sqrt(N)``.

    Examples
    --------
    >>> round(tail_factor(4.5), 1)
    31.1
    """
    return z * (2.0 * z * z + 1.0) / 6.0


def z_for(alpha: float, m: int) -> float:
    """The two-sided z of a Bonferroni/Šidák share ``alpha / m``.

    Examples
    --------
    >>> round(z_for(0.01, 1), 3), round(z_for(0.005, 1024), 2)
    (2.576, 4.57)
    """
    from scipy import special  # -ndtri(q) is scipy.stats.norm.isf(q), without importing scipy.stats

    return float(-special.ndtri(alpha / (2.0 * max(int(m), 1))))


def _expand(s: np.ndarray, pool: int, shape: tuple[int, int]) -> np.ndarray:
    return np.repeat(np.repeat(s, pool, axis=0), pool, axis=1)[: shape[0], : shape[1]]


class PixelCumulants:
    """The pixels' variance and third cumulant ``G1 s^3``, and their sums over square blocks, computed once per block size.

    Every tile level pools the pixels' cumulants over blocks of ``POOL``
    pixels or more (:func:`pooled_skewness`); levels up to ``POOL`` share
    one block size, so a run sums them once, not once per level. The sums
    are :func:`~ese_toolkit.gates.accumulate.tile_sums` of the same arrays
    (the same bits as summing them at every level). :meth:`block_sums` is
    safe to call from several threads (a lock guards the cache).

    Examples
    --------
    >>> pc = PixelCumulants(np.ones((4, 4, 1)), np.zeros((4, 4, 1)))
    >>> sk3, sv, npix = pc.block_sums(2)
    >>> sv[:, :, 0].tolist(), npix[:, :, 0].tolist()
    ([[4.0, 4.0], [4.0, 4.0]], [[4, 4], [4, 4]])
    """

    def __init__(self, variance: np.ndarray, skewness: np.ndarray) -> None:
        import threading

        var, g = np.asarray(variance), np.asarray(skewness, dtype=np.float64)
        v0 = np.where(var[:0] > 0, var[:0], 0.0)  # the dtypes the whole-array expressions give
        self.variance = np.empty(var.shape, v0.dtype)
        self.k3 = np.empty(np.broadcast_shapes(g.shape, var.shape), (np.nan_to_num(g[:0]) * v0**1.5).dtype)

        def fill(a: int, e: int) -> None:  # elementwise: any row split gives the same bits
            v = self.variance[a:e] = np.where(var[a:e] > 0, var[a:e], 0.0)
            self.k3[a:e] = np.nan_to_num(g[a:e]) * v**1.5

        h = var.shape[0]
        step = max(1, -(-h // (THREADS if var.size >= _SPLIT_ELEMENTS else 1)))
        run_all([lambda a=a: fill(a, min(a + step, h)) for a in range(0, h, step)])
        self._sums: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()

    def block_sums(self, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sum k3, sum variance, pixels)`` over the ``size x size`` blocks (edge blocks hold fewer pixels)."""
        with self._lock:
            got = self._sums.get(size)
        if got is None:
            (sk3, _), (sv, cnt) = tile_sums(self.k3, size), tile_sums(self.variance, size)
            got = (sk3, sv, cnt[:, :, None])
            with self._lock:
                got = self._sums.setdefault(size, got)
        return got

    def rows(self, start: int, stop: int) -> PixelCumulants:
        """The block rows ``start`` to ``stop`` of every :meth:`block_sums` (for one row range of a level)."""
        return _BlockRows(self, start, stop)  # type: ignore[return-value]


class _BlockRows:
    """A row range of a :class:`PixelCumulants`' block sums (the sums are the parent's, computed once)."""

    def __init__(self, parent: PixelCumulants, start: int, stop: int) -> None:
        self.parent, self.start, self.stop = parent, start, stop

    def block_sums(self, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(x[self.start : self.stop] for x in self.parent.block_sums(size))  # type: ignore[return-value]

    def rows(self, start: int, stop: int) -> _BlockRows:
        return _BlockRows(self.parent, self.start + start, self.start + stop)


def pooled_skewness(
    variance: np.ndarray,
    skewness: np.ndarray,
    *,
    n: int,
    k: int = 1,
    pixel_variance: np.ndarray | None = None,
    pixel_skewness: np.ndarray | None = None,
    pool: int = POOL,
    rule: str | None = None,
    pixels: PixelCumulants | None = None,
    rows: tuple[int, int] | None = None,
) -> np.ndarray:
    """Per element of a ``k x k`` tile level, the skewness pooled over its enclosing ``pool x pool``-pixel neighbourhood.

    The neighbourhood is the block of ``max(1, pool // k)`` elements square
    that holds the element (so at least the tile itself). The largest in
    magnitude (signed) of three pooled estimates:

    - from the pixels' cumulants (when ``pixel_variance``/``pixel_skewness``
      are given): for independent pixels the third cumulant and the variance
      of a sum add, so the block's ``sum k3_p / (sum var_p)^1.5`` scaled by
      ``sqrt(pixels in block / k^2)`` is a tile's skewness; every pixel's
      estimate enters, which makes it the least noisy;
    - the ``s^3``-weighted mean ``sum k3_j / sum s_j^3`` of the elements'
      own sample skewness (dominated by the elements that sampled the tail;
      it also sees skewness that correlated pixels put into a tile), and
    - their plain mean;

    each shrunk towards 0 by twice its standard error for normal data
    (``sqrt(6 / n)`` per element, averaged over the block). Zero-variance elements do not enter;
    a block without any variance gives NaN. With ``rule`` ``"pooled+tail"`` (``None``: :data:`DEFAULT_RULE`), where :func:`neighbourhood_tail` is larger than that
    magnitude, it replaces it (positive: a missed bright tail); ``"pooled"``
    is the block estimate alone.

    ``pixels`` (:class:`PixelCumulants`, shared by a run's levels) replaces
    ``pixel_variance``/``pixel_skewness`` with the same bits; ``rows=(a, e)``:
    only element rows ``a`` to ``e`` (block-aligned), the same bits as the
    whole level's (:func:`_pooled_rows`), so a level can be split over threads.

    Examples
    --------
    >>> v = np.ones((4, 4, 1)); g = np.zeros((4, 4, 1)); g[0, 0] = 4.0
    >>> round(float(pooled_skewness(v, g, n=10**6, pool=2, rule="pooled")[1, 1, 0]), 3)
    1.0
    >>> round(float(pooled_skewness(v, g, n=10**6, pool=2)[1, 1, 0]), 3)  # the neighbour's own tail
    3.992
    """
    rule = DEFAULT_RULE if rule is None else rule
    if rule not in SKEW_RULES:
        raise ValueError(f"rule must be one of {', '.join(SKEW_RULES)}; got {rule!r}")
    if rows is not None and tuple(rows) != (0, np.shape(variance)[0]):
        return _pooled_rows(variance, skewness, rows, n=n, k=k, pixel_variance=pixel_variance, pixel_skewness=pixel_skewness,
                            pool=pool, rule=rule, pixels=pixels)
    var = np.asarray(variance, dtype=np.float64)
    ok = var > 0
    g = np.where(ok, np.nan_to_num(np.asarray(skewness, dtype=np.float64)), 0.0)
    s3 = np.where(ok, var, 0.0) ** 1.5
    shape = var.shape[:2]
    b = max(1, pool // k)
    k3, w = tile_sums(g * s3, b)[0], tile_sums(s3, b)[0]
    gs, cnt = tile_sums(g, b)[0], tile_sums(ok.astype(np.float64), b)[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = 2.0 * np.sqrt(6.0 / (n * cnt))
        est = [shrink(k3 / w, margin), shrink(gs / cnt, margin)]
        if pixels is None and pixel_variance is not None and pixel_skewness is not None:
            pixels = PixelCumulants(pixel_variance, pixel_skewness)
        if pixels is not None:
            sk3, sv, npix = pixels.block_sums(k * b)
            est.append(shrink(sk3 / sv**1.5 * np.sqrt(npix / (k * k)), 2.0 * np.sqrt(6.0 / (n * npix)) / k))
    est = [np.nan_to_num(e) for e in est]
    out = est[0]
    for e in est[1:]:
        out = np.where(np.abs(e) > np.abs(out), e, out)
    out = _expand(np.where(cnt > 0, out, np.nan), b, shape)
    if rule == "pooled+tail":
        tail = neighbourhood_tail(var, skewness, n=n, k=k, pool=pool, abs_skewness=np.abs(g))  # |g| is the tail's |G1| (0 where no variance)
        out = np.where(np.isfinite(out) & (tail > np.abs(np.nan_to_num(out))), tail, out)
    return out


def _pooled_rows(variance, skewness, rows, *, n, k, pixel_variance, pixel_skewness, pool, rule, pixels) -> np.ndarray:
    """:func:`pooled_skewness` of the element rows ``rows``, from those rows and one block of rows on each side."""
    a, e = (int(x) for x in rows)
    h = np.shape(variance)[0]
    b = max(1, pool // k)
    if not (0 <= a < e <= h) or a % b or (e % b and e != h):
        raise ValueError(f"rows must be block-aligned (block {b}) within 0..{h}; got {rows!r}")
    lo, hi = max(a - b, 0), min(e + b, h)  # the tail's window reaches r = pool // (2k) <= b rows
    if pixels is None and pixel_variance is not None and pixel_skewness is not None:
        pixels = PixelCumulants(pixel_variance[lo * k : hi * k], pixel_skewness[lo * k : hi * k])
    elif pixels is not None:
        pixels = pixels.rows(lo // b, -(-hi // b))
    out = pooled_skewness(variance[lo:hi], skewness[lo:hi], n=n, k=k, pool=pool, rule=rule, pixels=pixels)
    return out[a - lo : e - lo]


def neighbourhood_tail(variance: np.ndarray, skewness: np.ndarray, *, n: int, k: int = 1, pool: int = POOL,
                       abs_skewness: np.ndarray | None = None) -> np.ndarray:
    """The largest own sample skewness of the varying elements in a window centred on each element, less its normal-noise level.

    The window is ``2 r + 1`` elements square with ``r = pool // (2 k)``
    (about ``pool`` pixels across, clipped at the image's edges; for tiles
    wider than ``pool / 2`` pixels, the element alone: its own tail). From it is subtracted the level that the largest ``|g|`` of
    ``m = (2 r + 1)^2`` normal samples of ``n`` exceeds with chance
    :data:`TAIL_Q`: ``sqrt(6 / n) z`` with ``z`` the two-sided Šidák
    quantile of ``TAIL_Q`` over ``m`` (:func:`z_for`). Negative results
    are 0. An element whose ``n`` values hold one rare bright sample has
    an own skewness near ``(n - 2) / sqrt(n - 1)``; its neighbours, which
    most likely missed the same kind of tail and look unskewed, inherit it.
    ``abs_skewness``: ``|G1|`` where the variance is positive and 0 elsewhere,
    when the caller has it (:func:`pooled_skewness` does).

    Examples
    --------
    >>> v = np.ones((8, 8, 1)); g = np.zeros((8, 8, 1)); g[4, 4] = 5.4
    >>> t = neighbourhood_tail(v, g, n=32, k=2, pool=8)
    >>> round(float(t[3, 3, 0]), 2), float(t[0, 0, 0])
    (3.66, 0.0)
    """
    if abs_skewness is None:  # |G1| of the varying elements, 0 elsewhere (a caller that has it passes it)
        var = np.asarray(variance, dtype=np.float64)
        abs_skewness = np.where(var > 0, np.abs(np.nan_to_num(np.asarray(skewness, dtype=np.float64))), 0.0)
    r = pool // (2 * max(int(k), 1))
    w = 2 * r + 1
    local = window_max(window_max(abs_skewness, r, axis=0), r, axis=1)
    return np.maximum(local - normal_skewness_max(n, w * w), 0.0)


def window_max(a: np.ndarray, r: int, *, axis: int) -> np.ndarray:
    """The largest value within ``r`` elements along ``axis`` (the window clipped at the edges) of non-negative ``a``.

    The same values as ``scipy.ndimage.maximum_filter1d(a, 2 r + 1, axis, mode="constant", cval=0)``
    for ``a >= 0`` (a maximum has no rounding): by doubling, the maxima of
    runs of ``1, 2, 4, ...`` elements, then two runs that cover the window.
    In numpy's loops, which release the GIL, so the levels' row ranges run
    on threads (:mod:`.threads`).

    Examples
    --------
    >>> window_max(np.array([0.0, 3.0, 0.0, 0.0, 1.0, 0.0]), 1, axis=0).tolist()
    [3.0, 3.0, 3.0, 1.0, 1.0, 1.0]
    """
    a = np.asarray(a)
    h = a.shape[axis]
    if r <= 0 or h == 0:
        return a

    def cut(i: int, j: int) -> tuple[slice, ...]:
        return (slice(None),) * axis + (slice(i, j),)

    shape = list(a.shape)
    shape[axis] = h + 2 * r
    run = np.zeros(shape, dtype=a.dtype)  # 0 <= every value: the clipped window
    run[cut(r, r + h)] = a
    w, s = 2 * r + 1, 1  # run[i] = max(padded[i : i + s])
    while 2 * s <= w:
        n = run.shape[axis] - s
        nxt = np.maximum(run[cut(0, n)], run[cut(s, s + n)])
        run, s = nxt, 2 * s
    return np.maximum(run[cut(0, h)], run[cut(w - s, w - s + h)])  # [i, i + s) and [i + w - s, i + w) cover [i, i + w)


def normal_skewness_max(n: int, m: int, *, q: float | None = None) -> float:
    """The level that the largest ``|G1|`` of ``m`` independent normal samples of size ``n`` exceeds with chance ``q``.

    ``G1`` is the adjusted sample skewness (:attr:`ese_toolkit.stats.Moments.skewness`);
    ``q`` defaults to :data:`TAIL_Q`. D'Agostino's transform of ``g1`` to a
    standard normal ``Z`` [3]_ is inverted at the two-sided Šidák quantile
    of ``q`` over ``m``. Below ``n = 8`` (where the transform does not
    hold) it is ``sqrt(n)``, the largest ``|G1|`` any sample reaches.

    Examples
    --------
    >>> round(normal_skewness_max(32, 1), 2), round(normal_skewness_max(32, 289), 2)
    (1.14, 2.2)
    """
    n = int(n)
    if n < 8:
        return math.sqrt(max(n, 0))
    z = z_for(TAIL_Q if q is None else q, m)
    b2 = 3.0 * (n * n + 27 * n - 70) * (n + 1) * (n + 3) / ((n - 2.0) * (n + 5) * (n + 7) * (n + 9))
    w2 = -1.0 + math.sqrt(2.0 * (b2 - 1.0))
    delta, a = 1.0 / math.sqrt(0.5 * math.log(w2)), math.sqrt(2.0 / (w2 - 1.0))
    g1 = a * math.sinh(z / delta) / math.sqrt((n + 1) * (n + 3) / (6.0 * (n - 2)))
    return g1 * math.sqrt(n * (n - 1)) / (n - 2)


def shrink(g: np.ndarray, margin: np.ndarray | float) -> np.ndarray:
    """``g`` moved towards 0 by ``margin`` (and not past it): a skewness estimate less its noise level."""
    return np.sign(g) * np.maximum(np.abs(g) - margin, 0.0)


def skew_testable(g: np.ndarray, n: int, z: float, *, rho: float | None = None) -> np.ndarray:
    """Where ``|g| / sqrt(n) * tail_factor(z) <= rho`` (default :data:`SKEW_RHO`; NaN: not testable).

    Examples
    --------
    >>> skew_testable(np.array([0.0, 0.05, 2.0, np.nan]), 32, 4.5).tolist()
    [True, True, False, False]
    """
    with np.errstate(invalid="ignore"):
        return np.abs(np.asarray(g)) / math.sqrt(n) * tail_factor(z) <= (SKEW_RHO if rho is None else rho)


def renders_needed(g: float, z: float, *, rho: float | None = None) -> int:
    """Renders (at the same spp) for which skewness ``g`` passes the screen at ``z``.

    Examples
    --------
    >>> renders_needed(0.5, 4.0)
    121
    """
    return int(math.ceil((abs(g) * tail_factor(z) / (SKEW_RHO if rho is None else rho)) ** 2))
