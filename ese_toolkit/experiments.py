r"""Experiments from the poster and paper that need no renderer.

:func:`error_expectation` is the poster's toy integration figure
("Contribution: Error expectation"): why the MSE of *one* run is an unstable
measure and the mean of the proxy's MSEs is not.

The integrand is :math:`f(x) = 1 / (x + \varepsilon)` with
:math:`\varepsilon = 10^{-4}` and :math:`x` uniform on [0, 1] (pdf 1):

.. math::

    I = \int_0^1 f = \ln\frac{1 + \varepsilon}{\varepsilon} = \ln 10001
      \approx 9.21044036697652, \qquad
    \operatorname{Var} f = \frac{1}{\varepsilon} - \frac{1}{1 + \varepsilon} - I^2
      \approx 9914.1679 .

References
----------
.. [1] A. Celarek. Quantifying the Convergence of Light-Transport Algorithms
   (poster), TU Wien, "Contribution: Error expectation".
.. [2] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._validate import check_positive_int
from .errors import InputError

__all__ = ["error_expectation", "TOY_EPSILON", "TOY_EXACT", "TOY_VARIANCE"]

#: The offset of the toy integrand ``f(x) = 1 / (x + TOY_EPSILON)``.
TOY_EPSILON = 1e-4
#: Its exact integral over [0, 1], ``ln(10001)``.
TOY_EXACT = math.log1p(1.0 / TOY_EPSILON)
#: Its exact variance under uniform sampling.
TOY_VARIANCE = 1.0 / TOY_EPSILON - 1.0 / (1.0 + TOY_EPSILON) - TOY_EXACT**2

_CHUNK = 1 << 18  # samples per pixel and chunk: bounded memory (~10 MB per array at 5 pixels)


def _grid(n_max: int, per_decade: int) -> np.ndarray:
    top = int(math.floor(per_decade * math.log10(n_max) + 1e-9))
    n = np.unique(np.rint(10.0 ** (np.arange(top + 1) / per_decade)).astype(np.int64))
    return n[n <= n_max]


def error_expectation(
    *, n_max: int = 10**7, per_decade: int = 20, pixels: int = 5, seed: int = 0
) -> Any:
    r"""The three curves of the poster's "Error expectation" plot.

    Each of ``pixels`` independent "pixels" draws ``n_max`` uniform samples
    ``x_i`` and evaluates ``f(x_i) = 1 / (x_i + 1e-4)``. At every ``N`` of a
    logarithmic grid (``per_decade`` values per decade, rounded to integers,
    duplicates dropped) the curves are:

    - ``closed_form``: the exact expected MSE ``Var / N`` (curve A);
    - ``traditional``: the squared error of the ``N``-sample mean, averaged
      over the pixels, :math:`\frac1P\sum_p (\bar f_{p,N} - I)^2`, what one
      run of an ``N``-sample algorithm measures (curve B; it stays unstable);
    - ``proxy``: the proxy algorithm's estimate of the expected MSE, the mean
      of the ``N`` one-sample MSEs divided by ``N``,
      :math:`\frac1P\sum_p \frac1N \sum_{i \le N} (f(x_{p,i}) - I)^2 / N`
      (curve C; it follows A).

    Samples are streamed in chunks with running sums, so memory stays bounded
    at any ``n_max``; ``n_max = 10**7`` takes a few seconds. Sample ``i`` of
    pixel ``p`` is draw ``i * pixels + p`` of the generator, whatever the chunking.

    Parameters
    ----------
    n_max
        Largest sample count ``N``.
    per_decade
        Grid values per decade of ``N``.
    pixels
        Independent integrations averaged (the poster uses 5).
    seed
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    pandas.DataFrame
        Columns ``N``, ``closed_form``, ``traditional``, ``proxy``; one row per
        grid value. ``attrs`` holds ``exact``, ``variance`` and ``epsilon``.

    References
    ----------
    .. [1] A. Celarek. Quantifying the Convergence of Light-Transport Algorithms
       (poster), "Contribution: Error expectation".
    .. [2] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error
       of Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019.

    Examples
    --------
    >>> df = error_expectation(n_max=1000, per_decade=5)
    >>> list(df.columns)
    ['N', 'closed_form', 'traditional', 'proxy']
    >>> df["N"].tolist()
    [1, 2, 3, 4, 6, 10, 16, 25, 40, 63, 100, 158, 251, 398, 631, 1000]
    >>> round(float(df["closed_form"].iloc[-1]), 4)
    9.9142
    """
    import pandas as pd

    n_max = check_positive_int("n_max", n_max)
    per_decade = check_positive_int("per_decade", per_decade)
    pixels = check_positive_int("pixels", pixels)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer; got {seed!r}")

    grid = _grid(n_max, per_decade)
    trad, proxy = _stream_curves(grid, pixels, int(seed))
    df = pd.DataFrame(
        {"N": grid, "closed_form": TOY_VARIANCE / grid.astype(np.float64), "traditional": trad, "proxy": proxy}
    )
    df.attrs.update({"exact": TOY_EXACT, "variance": TOY_VARIANCE, "epsilon": TOY_EPSILON})
    return df


def _stream_curves(grid: np.ndarray, pixels: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(traditional, proxy)`` at every ``N`` of ``grid``: the samples streamed in chunks with running sums per pixel."""
    trad = np.empty(grid.size)
    proxy = np.empty(grid.size)
    rng = np.random.default_rng(seed)
    sum1 = np.zeros(pixels)  # running sum of f - I per pixel
    sum2 = np.zeros(pixels)  # running sum of (f - I)^2 per pixel
    done = 0
    g = 0  # next grid index
    while g < grid.size:
        size = min(_CHUNK, int(grid[-1]) - done)
        # Sample-major draws: the stream does not depend on the chunk size.
        d = 1.0 / (rng.random((size, pixels)).T + TOY_EPSILON) - TOY_EXACT
        c1 = np.cumsum(d, axis=1)
        c1 += sum1[:, None]
        d *= d
        c2 = np.cumsum(d, axis=1)
        c2 += sum2[:, None]
        stop = int(np.searchsorted(grid, done + size, side="right"))
        idx = grid[g:stop] - done - 1
        n = grid[g:stop].astype(np.float64)
        trad[g:stop] = np.mean((c1[:, idx] / n) ** 2, axis=0)
        proxy[g:stop] = np.mean(c2[:, idx] / n, axis=0) / n
        sum1 = c1[:, -1].copy()
        sum2 = c2[:, -1].copy()
        done += size
        g = stop
    return trad, proxy
