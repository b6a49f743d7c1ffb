r"""Judging elements no render varies in: exact bounds for non-negative, bounded estimates.

When all ``N`` renders show the same value ``c`` at a pixel whose reference
is ``r``, no t-test applies, but non-negativity still bounds the chance of
that under "unbiased" (values ``X >= 0`` with mean ``r``):

- ``c > r``: ``P(X >= c) <= r / c`` (Markov), so ``P(all N at c) <= (r / c)^N``;
- ``c < r``: with an upper bound ``B`` on the values, ``P(X <= c) <= (B - r) / (B - c)``
  (Markov applied to ``B - X``), so ``P(all N at c) <= ((B - r) / (B - c))^N``.

``B`` is ``max_value`` when given, else the largest value seen anywhere in the
set (renders and reference). A tile whose pixels are all constant gets the
product of its pixels' bounds (independent pixels): a 3x3 emitter shown at
4.0 instead of 5.0 is caught although each pixel alone is not. A pixel 98%
covered by an emitter that shows no miss in 32 renders has ``0.98^32 = 0.52``
and passes.
"""

from __future__ import annotations

import numpy as np

from .accumulate import tile_sums
from .pixel import equals_reference
from .precision import shrink_difference

__all__ = ["constant_log_bound", "tile_constant_log_bound"]


def constant_log_bound(value: np.ndarray, reference: np.ndarray, n: int, bound: float, *, tol: np.ndarray | float | None = None) -> np.ndarray:
    """``log`` of the bound on ``P(all n renders at value)`` per element (0 where value equals the reference).

    ``tol``: the reference's precision (:mod:`.precision`); the value is
    moved toward the reference by it first (0 within it).

    Examples
    --------
    >>> lb = constant_log_bound(np.array([4.0, 1.0, 2.0]), np.array([5.0, 0.98, 2.0]), 32, 10.0)
    >>> np.exp(lb).round(4).tolist()
    [0.0029, 0.5239, 1.0]
    """
    r = np.asarray(reference, dtype=np.float64)
    c0 = np.asarray(value, dtype=np.float64)
    r = np.broadcast_to(r, c0.shape)
    c = r + shrink_difference(c0 - r, tol) if tol is not None else c0
    b = max(float(bound), float(np.nanmax(r)) if r.size else 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        above = n * np.log(np.where(c > 0, np.maximum(r, 0.0) / c, 1.0))
        below = n * np.log(np.where(b > c, (b - r) / (b - c), 0.0))
    out = np.where(c > r, above, below)
    return np.where(equals_reference(c, r), 0.0, np.minimum(out, 0.0))


def tile_constant_log_bound(
    varying: np.ndarray, log_bound: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per ``k x k`` tile: whether every pixel is constant over the renders, and the summed log bound.

    ``varying`` and ``log_bound`` are per-pixel ``H x W x c``.
    """
    if k == 1:
        return ~varying, np.where(varying, 0.0, log_bound)
    nvar = tile_sums(varying.astype(np.float64), k)[0]
    lsum = tile_sums(np.where(varying, 0.0, log_bound), k)[0]
    return nvar == 0, lsum
