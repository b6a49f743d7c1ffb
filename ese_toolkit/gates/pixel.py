"""Per-element statistics of a render set: streaming moments, tiles and t-tests.

One pass over the renders (:func:`.stream.pixel_moments`) accumulates per-pixel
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

from .accumulate import tile_sums
from .precision import shrink_difference

__all__ = [
    "TESTS",
    "ZERO_TOLERANCE",
    "PixelMoments",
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
