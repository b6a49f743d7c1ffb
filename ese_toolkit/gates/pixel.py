"""Per-element statistics of a render set: streaming moments, tiles and t-tests.

One pass over the renders (:func:`pixel_moments`) accumulates per-pixel
mean, variance and (optionally) the third central moment with the mergeable
:class:`~ese_toolkit.stats.Moments`, at several tile sizes at once (the
per-render arithmetic is in :mod:`.accumulate`: the channel planes as
decoded, a tile pyramid, a fused moment update); :func:`t_test` turns them
into Student or Welch t-statistics against a reference [1]_.

References
----------
.. [1] A. Jung, J. Hanika, C. Dachsbacher. Detecting Bias in Monte Carlo
   Renderers using Welch's t-test. JCGT 9(2), 2020.
.. [2] D. D. Boos, J. M. Hughes-Oliver. How large does n have to be for Z and
   t intervals? The American Statistician 54(2), 2000.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import check_choice, check_positive_int
from ..color import COLOR_MODES
from .accumulate import tile_sums
from .precision import shrink_difference

__all__ = [
    "TESTS",
    "ZERO_TOLERANCE",
    "PixelMoments",
    "pixel_moments",
    "tile_means",
    "tile_variance_of_mean",
    "equals_reference",
    "t_test",
]


#: Test name -> description; ``"auto"`` picks ``welch`` when the reference's variance is given.
TESTS: dict[str, str] = {
    "auto": "Welch's t-test when the reference's variance is given, else the one-sample t-test",
    "t": "one-sample Student t-test of the renders' mean against the reference (reference exact)",
    "welch": "Welch's unequal-variance t-test (reference with its own variance and sample count)",
}


#: Relative tolerance at which a zero-variance element "equals" the reference
#: (float32 storage of renders and references).
ZERO_TOLERANCE = 1e-6


def equals_reference(mean: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Where ``mean`` equals ``ref`` to :data:`ZERO_TOLERANCE` (relative).

    Examples
    --------
    >>> equals_reference(np.array([1.0, 1.0, 0.0]), np.array([1.0 + 1e-8, 1.1, 0.0])).tolist()
    [True, False, True]
    """
    m, r = np.asarray(mean), np.asarray(ref)
    return np.abs(m - r) <= ZERO_TOLERANCE * np.maximum(np.abs(m), np.abs(r))


def tile_means(x: np.ndarray, k: int) -> np.ndarray:
    """Average ``H x W x c`` over ``k x k`` tiles; edge tiles average the pixels they have.

    Examples
    --------
    >>> tile_means(np.arange(9.0).reshape(3, 3, 1), 2)[:, :, 0].tolist()
    [[2.0, 3.5], [6.5, 8.0]]
    """
    a = np.asarray(x, dtype=np.float64)
    if k == 1:
        return a
    s, cnt = tile_sums(a, k)
    return s / cnt[:, :, None]


def tile_variance_of_mean(var: np.ndarray, k: int) -> np.ndarray:
    """Variance of a tile mean from per-pixel variances, assuming independent pixels."""
    if k == 1:
        return var
    s, cnt = tile_sums(var, k)
    return s / (cnt * cnt)[:, :, None]


@dataclass(frozen=True, eq=False)
class PixelMoments:
    """Per-pixel (or per-tile) mean and variance of a render set, from one streaming pass.

    ``mean``/``variance`` are ``H' x W' x c`` (``H' = ceil(H / tile)``; ``c``
    is 1 for luminance, 3 for RGB), ``image_means`` is ``N x c`` (each
    render's whole-image mean), ``shape`` the untiled ``(H, W)``;
    ``min_value``/``max_value`` the extreme pixel values over all renders
    (in the colour mode).
    """

    n: int
    mean: np.ndarray
    variance: np.ndarray
    image_means: np.ndarray
    shape: tuple[int, int]
    tile: int
    color: str
    names: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]
    time_s: np.ndarray
    spp: np.ndarray
    found_reference: Path | None = None
    source: dict[str, Any] = field(default_factory=dict)
    skewness: np.ndarray | None = None
    by_tile: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    min_value: float = float("nan")
    max_value: float = float("nan")
    digests: tuple[str, ...] = ()
    pair_sq_diff: np.ndarray | None = None
    self_convergence: Any = None

    @property
    def pair_index(self) -> np.ndarray:
        """``P x 2`` positions of the consecutive renders whose :attr:`pair_sq_diff` was measured."""
        i = np.arange(len(self.digests) - 1)
        return np.stack([i, i + 1], axis=1)

    def at_tile(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(mean, variance, skewness)`` at tile size ``k`` (one of those accumulated)."""
        if k == self.tile:
            return self.mean, self.variance, self.skewness
        if k not in self.by_tile:
            raise ValueError(f"tile size {k} was not accumulated; have {sorted({self.tile, *self.by_tile})}")
        return self.by_tile[k]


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
    from .stream import gate_moments

    check_choice("color", color, COLOR_MODES)
    k = 1 if tile is None else check_positive_int("tile", tile)
    channels = tuple(channels) if channels is not None else None
    items, found_ref, info = items_and_reference(renders, None, not_render=not_render)
    also = [check_positive_int("tile", t) for t in also_tiles]
    return gate_moments(items, info=info, found_reference=found_ref, shape=shape, color=color, tile=k, also_tiles=also, skewness=skewness,
                        layer=layer, channels=channels, transfer=transfer, reference=reference, reference_digest=reference_digest,
                        workers=workers, dask=dask, cache_dir=cache_dir, progress=progress)


def t_test(mean, var, n, ref, ref_var=None, ref_n=None, tol=None, *, where=None):
    """t, df and two-sided p per element; zero-variance elements are decided exactly.

    ``tol`` (per element, or ``None``) is the reference's own precision
    (:mod:`.precision`): the difference is shrunk toward 0 by it before it is
    divided by its standard error, and a zero-variance element within it
    equals the reference.

    ``where`` (a boolean mask of the elements' shape, or ``None``: all): the
    elements whose p-value is wanted; elsewhere ``p`` is NaN, except at
    zero-variance elements, whose p is always given (it is exact). Every
    operation is elementwise, so an element's ``t`` and ``p`` have the same
    bits whatever the mask or however the arrays are split.

    (Johnson's 1978 skewness-corrected t was tried for skewed pixels: it
    added the noise of the sample skewness to t and broke the calibration on
    Gaussian data at N = 20, so skewed pixels are screened out instead.)
    """
    v1 = var / n
    if ref_var is None:
        se2 = v1
        df = float(n - 1)
    else:
        v2 = ref_var / ref_n
        se2 = v1 + v2
        with np.errstate(divide="ignore", invalid="ignore"):
            df = se2 * se2 / (v1 * v1 / (n - 1) + v2 * v2 / (ref_n - 1))
        df = np.where(np.isfinite(df), df, float(min(n, ref_n) - 1))
    diff = shrink_difference(mean - ref, tol)
    zero = ~(np.asarray(se2) > 0)
    if zero.shape != diff.shape:
        shape = np.broadcast_shapes(zero.shape, diff.shape)
        zero, diff = np.broadcast_to(zero, shape).copy(), np.broadcast_to(diff, shape)
    equal = _equal_where(zero, mean, ref, diff)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = diff / np.sqrt(se2)
    if zero.any():
        t = np.where(zero, np.where(equal, 0.0, np.copysign(np.inf, diff)), t)
    return t, _p_two_sided(t, df, zero, equal, where), zero, equal


def _equal_where(zero: np.ndarray, mean, ref, diff: np.ndarray) -> np.ndarray:
    """``zero & (equals_reference(mean, ref) | (diff == 0))``, evaluated only at the zero-variance elements."""
    equal = np.zeros(np.shape(zero), dtype=bool)
    if zero.any():
        m, r = np.broadcast_to(mean, equal.shape), np.broadcast_to(ref, equal.shape)
        equal[zero] = equals_reference(m[zero], r[zero]) | (diff[zero] == 0)
    return equal


def _p_two_sided(t: np.ndarray, df, zero: np.ndarray, equal: np.ndarray, where: np.ndarray | None) -> np.ndarray:
    """``2 stdtr(max(df, 1), -|t|)`` where asked and the variance is positive; exactly 1 (equal) or 0 at zero variance."""
    from scipy import special  # stdtr(df, -|t|) is scipy.stats.t.sf(|t|, df), without importing scipy.stats

    if where is None and not zero.any():
        return 2.0 * special.stdtr(np.maximum(df, 1.0), -np.abs(t))
    p = np.full(np.shape(t), np.nan)
    p[zero] = np.where(equal[zero], 1.0, 0.0)
    ask = ~zero if where is None else (np.asarray(where, dtype=bool) & ~zero)
    if ask.any():
        d = np.maximum(df, 1.0)
        p[ask] = 2.0 * special.stdtr(np.broadcast_to(d, ask.shape)[ask] if np.ndim(d) else d, -np.abs(t[ask]))
    return p
