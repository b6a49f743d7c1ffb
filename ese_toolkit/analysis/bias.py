"""The bias² / variance split of ``E[MSE]``.

With ``e_n`` the error image of render ``n`` (``N`` renders, ``P`` pixel
elements: pixels, times channels in RGB mode), ``ē`` the per-pixel mean
error (``X̄ - R``) and ``s²`` the per-pixel sample variance of the error
(``N - 1`` denominator), the headline estimate ``E[MSE] = mean_n MSE_n``
(estimate "C" of Celarek et al. [1]_) is, per pixel and exactly,
``mean_n e_n² = ē² + (N - 1)/N s²``. Its split is

- ``variance = mean over pixels of s²``: the unbiased estimate of the
  per-render error variance ``σ²`` (what more renders of the same kind
  would not remove);
- ``bias2 = mean over pixels of (ē² - s²/N)``: the unbiased estimate of the
  squared bias ``μ²`` (``E[ē²] = μ² + σ²/N``), which can be negative for an
  unbiased set;

so that ``bias2 + variance = E[MSE]``. To make the sum hold to the last bit
in floating point, ``bias2`` is computed as ``E[MSE] - variance`` (the plain
formula agrees to rounding, about 1e-15 relative) and moved by at most a few
ulp where rounding would break the sum.

The interval of ``bias2`` is normal with the variance of a degree-2
U-statistic (Hoeffding [2]_): per pixel ``ē² - s²/N`` is the U-statistic of
the kernel ``h(a, b) = <e_a, e_b> / P``, whose variance is
``(4 (N - 2) σ₁² + 2 σ₂²) / (N (N - 1))`` with ``σ₂² = Var h`` and
``σ₁² = Var(<e_a, μ> / P)``. ``σ₂²`` is the variance of ``h`` over the
consecutive render pairs the analysis measured for its independence check
(``h = (MSE_a + MSE_b) / 2 - D_ab / (2 P)``), so it holds for spatially
correlated noise; ``σ₁²`` is the plug-in ``sum over pixels of (ē² - s²/N) s² / P²``
(at least 0; pixel errors taken independent, where
``E[(ē² - s²/N) s²] ≈ μ² σ²``). Without that sum (an analysis saved by an older version) the
covariance of successive pairs that share a render stands in for ``σ₁²``.
The interval is ``bias2 ± t_{M-1} sqrt(Var)``, ``M`` the number of measured
pairs (Student's t, as ``σ₂²`` is estimated from them). Measured coverage of
the 95% interval over 200 seeded trials of 16 x 16 pixels
(``benchmarks/bench_bias_split.py``, table in docs/method.md): 0.915-0.98 for
Gaussian and lognormal noise with N = 10 and 40, biased or not; 0.92 for a
biased set under noise shared by 2 x 2 pixel blocks at N = 40 (the pixel
plug-in of ``σ₁²`` takes pixels as independent, so correlated noise makes
the interval of a biased set a little short).

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
.. [2] W. Hoeffding. A class of statistics with asymptotically normal
   distribution. Ann. Math. Statist. 19(3), 1948.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..stats import Interval

__all__ = ["BIAS2_METHOD", "VARIANCE_METHOD", "bias_variance", "plain_bias2"]

#: The estimator and interval of ``bias2``, as ``summary.json`` names them.
BIAS2_METHOD = ("bias2 = mean over pixels of (mean error)^2 - s^2/N (unbiased for the squared bias), computed as E[MSE] - variance; "
                "interval: t with (pairs - 1) dof, Hoeffding U-statistic variance (Var h over consecutive render pairs, "
                "sigma_1^2 by the pixel plug-in sum (mean^2 - s^2/N) s^2 / P^2)")
#: The estimator of ``variance``.
VARIANCE_METHOD = "variance = mean over pixels of s^2, the per-pixel sample variance of the error (N-1)"


def plain_bias2(errors: np.ndarray) -> float:
    """``mean over pixels of (ē² - s²/N)`` from the ``N x ...`` error images (the plain formula, for tests).

    Examples
    --------
    >>> e = np.array([[1.0, 2.0], [3.0, 2.0]])
    >>> plain_bias2(e)  # column means 2, 2; s² 2, 0
    3.5
    """
    e = np.asarray(errors, dtype=np.float64)
    n = e.shape[0]
    return float(np.mean(e.mean(axis=0) ** 2 - e.var(axis=0, ddof=1) / n))


def _exact_difference(total: float, part: float) -> float:
    """``total - part``, moved by a few ulp if needed so that ``result + part == total`` in float64."""
    b = total - part
    for _ in range(8):
        s = b + part
        if s == total:
            break
        b = float(np.nextafter(b, -math.inf if s > total else math.inf))
    return b


def _hoeffding(h: np.ndarray, p: np.ndarray, n: int, *, sigma1: float | None) -> float:
    """``(4 (N - 2) σ₁² + 2 σ₂²) / (N (N - 1))`` with ``σ₂² = Var h``; ``σ₁²`` given, else the covariance of successive sharing pairs."""
    dev = h - h.mean()
    s2 = float(dev @ dev) / (len(h) - 1)
    share = p[1:, 0] == p[:-1, 1]
    if sigma1 is not None:
        s1 = sigma1
    else:
        s1 = float(np.sum(dev[1:] * dev[:-1] * share)) / max(int(share.sum()), 1) if share.any() else 0.0
    return (4.0 * (n - 2) * max(s1, 0.0) + 2.0 * s2) / (n * (n - 1))


def bias_variance(
    expected_mse: float,
    error_variance_sum: float,
    n_elements: int,
    *,
    n: int,
    mse: Any = None,
    pair_index: Any = None,
    pair_sq_diff: Any = None,
    bias_noise_sum: float = math.nan,
    confidence: float = 0.95,
) -> tuple[Interval, float]:
    """``(bias2 with its interval, variance)``, the split of ``expected_mse`` (see the module docstring).

    Parameters
    ----------
    expected_mse
        ``E[MSE] = mean_n MSE_n``.
    error_variance_sum
        Sum over pixel elements of the per-pixel error variance ``s²`` (N-1).
    n_elements
        ``P``, the number of pixel elements (pixels x channels).
    n
        The number of renders.
    mse, pair_index, pair_sq_diff
        Per-render MSE, the ``M x 2`` consecutive pairs and their
        ``D_ab = sum of (e_a - e_b)²`` (for the interval; without them it is NaN).
    bias_noise_sum
        ``sum over pixel elements of (ē² - s²/N) s²`` (the plug-in of ``σ₁²``); NaN:
        the covariance of successive pairs instead.
    confidence
        Coverage of the interval.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> e = rng.normal(0.5, 1.0, size=(40, 8, 8))
    >>> pairs = np.array([(i, i + 1) for i in range(39)])
    >>> d = np.array([np.square(e[a] - e[b]).sum() for a, b in pairs])
    >>> mse = np.square(e).mean(axis=(1, 2))
    >>> s2 = e.var(axis=0, ddof=1)
    >>> b2, var = bias_variance(mse.mean(), s2.sum(), 64, n=40, mse=mse, pair_index=pairs, pair_sq_diff=d,
    ...                         bias_noise_sum=float(np.sum((e.mean(axis=0) ** 2 - s2 / 40) * s2)))
    >>> bool(b2.value + var == mse.mean()), round(b2.value, 2), round(var, 1), b2.low < 0.25 < b2.high
    (True, 0.24, 1.0, True)
    """
    from scipy import special  # stdtrit(df, q) is scipy.stats.t.ppf(q, df), without importing scipy.stats (seconds)

    variance = float(error_variance_sum) / int(n_elements) if n_elements else math.nan
    value = _exact_difference(float(expected_mse), variance) if math.isfinite(variance) else math.nan
    var_u, df = math.nan, 1
    if mse is not None and pair_index is not None and pair_sq_diff is not None:
        m = np.asarray(mse, dtype=np.float64)
        p = np.asarray(pair_index, dtype=np.int64).reshape(-1, 2)
        d = np.asarray(pair_sq_diff, dtype=np.float64)
        if len(d) >= 2 and len(d) == len(p) and n >= 3 and len(m) == n:
            h = (m[p[:, 0]] + m[p[:, 1]]) / 2.0 - d / (2.0 * int(n_elements))
            s1 = float(bias_noise_sum) / int(n_elements) ** 2 if math.isfinite(bias_noise_sum) else None
            var_u, df = _hoeffding(h, p, n, sigma1=s1), len(d) - 1
    half = float(special.stdtrit(df, 0.5 + confidence / 2.0)) * math.sqrt(var_u) if math.isfinite(var_u) else math.nan
    note = "" if math.isfinite(half) else "no interval: fewer than 2 measured render pairs"
    iv = Interval(value, value - half, value + half, confidence, "t, pairs - 1 dof (Hoeffding U-statistic variance: render pairs, pixel plug-in)", int(n),
                  reliable=math.isfinite(half) and n >= 10, note=note or ("" if n >= 10 else "fewer than 10 renders"))
    return iv, variance
