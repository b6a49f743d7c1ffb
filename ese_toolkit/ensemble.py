"""The Error Spectrum Ensemble: renders sorted by MSE, and percentile-band means.

The renders are sorted by ``MSE_n`` ascending with a stable sort. Borders
``b_1 < ... < b_m`` (percent) give ``m + 1`` bands; the band from ``a`` to
``b`` percent holds sorted indices ``floor(a N / 100)`` to
``floor(b N / 100) - 1`` (integer arithmetic). Each band's curve is the mean
radial average of its renders; the ensemble mean over all N is one more curve.
(The paper's MATLAB code rotates the MSE vector with ``fftshift`` before
sorting; that misplaces spectra and is not reproduced here.)

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019, Sec. 4.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._validate import check_borders

__all__ = ["ensemble_columns", "DEFAULT_BORDERS", "band_edges", "band_indices", "band_label", "ensemble_bands"]

DEFAULT_BORDERS = (10, 20, 50, 80, 90)


def band_label(lo: float, hi: float) -> str:
    """``"10-20"``; whole numbers without a decimal point."""
    f = lambda v: f"{v:g}"  # noqa: E731
    return f"{f(lo)}-{f(hi)}"


def band_edges(borders: Sequence[float] = DEFAULT_BORDERS) -> list[tuple[float, float]]:
    """``[(0, b1), (b1, b2), ..., (bm, 100)]``."""
    b = (0.0, *check_borders(borders), 100.0)
    return list(zip(b[:-1], b[1:]))


def _floor_pct(p: float, n: int) -> int:
    # floor(p * n / 100) exactly, also for fractional borders like 12.5.
    from fractions import Fraction

    return int(Fraction(str(p)) * n // 100)


def band_indices(mse: np.ndarray, *, borders: Sequence[float] = DEFAULT_BORDERS) -> list[np.ndarray]:
    """For each band, the input indices of its renders (sorted by MSE).

    Examples
    --------
    >>> [b.tolist() for b in band_indices(np.array([5., 1., 4., 2., 3.]), borders=(20, 60))]
    [[1], [3, 4], [2, 0]]
    """
    order = np.argsort(np.asarray(mse), kind="stable")
    n = order.size
    out = []
    for lo, hi in band_edges(borders):
        out.append(order[_floor_pct(lo, n) : _floor_pct(hi, n)])
    return out


def ensemble_columns(
    mse: np.ndarray,
    radial: np.ndarray,
    frequencies: np.ndarray,
    *,
    borders: Sequence[float] = DEFAULT_BORDERS,
) -> dict[str, np.ndarray]:
    """The columns of :func:`ensemble_bands` as numpy arrays (no pandas).

    Examples
    --------
    >>> cols = ensemble_columns(np.array([1.0, 2.0, 3.0, 4.0]), np.eye(4)[:, :2], np.array([0.0, 0.25]), borders=(50,))
    >>> cols["band"].tolist(), cols["power"].tolist()
    (['0-50', '0-50', '50-100', '50-100', 'mean', 'mean'], [0.5, 0.5, 0.0, 0.0, 0.25, 0.25])
    """
    radial = np.asarray(radial, dtype=np.float64)
    freqs = np.asarray(frequencies, dtype=np.float64)
    if radial.ndim != 2 or radial.shape[0] != len(mse) or radial.shape[1] != freqs.size:
        raise ValueError(f"radial must be N x K = {len(mse)} x {freqs.size}; got {radial.shape}")
    frames = []
    edges = band_edges(borders)
    for (lo, hi), idx in zip(edges, band_indices(mse, borders=borders)):
        power = radial[idx].mean(axis=0) if idx.size else np.full(freqs.size, np.nan)
        frames.append((band_label(lo, hi), lo, hi, idx.size, power))
    frames.append(("mean", 0.0, 100.0, radial.shape[0], radial.mean(axis=0)))
    return {
        "band": np.repeat([f[0] for f in frames], freqs.size),
        "lo": np.repeat(np.asarray([f[1] for f in frames], dtype=np.float64), freqs.size),
        "hi": np.repeat(np.asarray([f[2] for f in frames], dtype=np.float64), freqs.size),
        "n": np.repeat(np.asarray([f[3] for f in frames], dtype=np.int64), freqs.size),
        "frequency": np.tile(freqs, len(frames)),
        "power": np.concatenate([f[4] for f in frames]),
    }


def ensemble_bands(
    mse: np.ndarray,
    radial: np.ndarray,
    frequencies: np.ndarray,
    *,
    borders: Sequence[float] = DEFAULT_BORDERS,
):
    """The ensemble as a long table.

    Parameters
    ----------
    mse
        ``N`` per-render MSE values.
    radial
        ``N x K`` radial averages, same order as ``mse``.
    frequencies
        ``K`` frequencies (cycles per pixel).
    borders
        Percentile borders.

    Returns
    -------
    pandas.DataFrame
        Columns ``band, lo, hi, n, frequency, power``; one row per band and
        frequency, bands in order, then ``"mean"`` (lo 0, hi 100). A band with
        no renders (small N) has ``n = 0`` and NaN power
        (:func:`ensemble_columns` without pandas).
    """
    import pandas as pd

    return pd.DataFrame(ensemble_columns(mse, radial, frequencies, borders=borders))
