"""Streaming accumulators and the expected-MSE confidence intervals.

:class:`Moments` and :class:`ShiftedMoments` (re-exported from
:mod:`ese_toolkit.moments`) are the stream's one moments algorithm: shifted
sums within a chunk, merged by Chan et al.'s [3]_ and Pébay's [6]_ pairwise
formulas in float64, so chunks computed by separate processes or Dask workers
combine exactly as one pass would (up to floating-point rounding, made
deterministic by merging in a fixed order).

:func:`expected_mse_interval` estimates ``E[MSE]`` (the poster's estimate "C")
as the mean of the per-render MSE values, with a confidence interval chosen
from :data:`INTERVAL_METHODS` by name.

References
----------
.. [1] A. Celarek et al. Quantifying the Error of Light Transport Algorithms.
   CGF 38(4), EGSR 2019.
.. [2] B. P. Welford. Note on a method for calculating corrected sums of
   squares and products. Technometrics 4(3), 1962.
.. [3] T. F. Chan, G. H. Golub, R. J. LeVeque. Updating formulae and a
   pairwise algorithm for computing sample variances. COMPSTAT 1982.
.. [4] B. Efron. Better bootstrap confidence intervals. JASA 82(397), 1987 (BCa).
.. [5] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12
   (bootstrap-t). Chapman & Hall, 1993.
.. [6] P. Pébay. Formulas for robust, one-pass parallel computation of
   covariances and arbitrary-order statistical moments. Sandia report
   SAND2008-6212, 2008.
.. [7] P. Hall. The Bootstrap and Edgeworth Expansion, sec. 3.10. Springer, 1992
   (the bootstrap-t's coverage error on skewed data).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ._validate import check_choice, check_probability
from .errors import InputError
from .moments import Moments, ShiftedMoments

__all__ = [
    "Moments",
    "ShiftedMoments",
    "Interval",
    "INTERVAL_METHODS",
    "MIN_RENDERS",
    "expected_mse_interval",
    "mean_interval",
    "log_spread",
    "renders_needed",
    "HEAVY_SHARE",
    "rounding_zero",
]


@dataclass(frozen=True)
class Interval:
    """An estimate with a confidence interval, and how it was made.

    ``reliable`` is False, with the reason in ``note``, when the renders are
    too few for the method or for the spread of the values
    (:func:`renders_needed` of :func:`log_spread`, a diagnostic taken from
    the middle half of the values, so a sample that happened to miss the
    right tail is not the one called reliable). ``heavy_tail_observed``
    records that one value holds more than a quarter of the sum
    (``max_share``): the tail is in this sample and the estimate rests on
    it. A tail that no render hit cannot be seen by any diagnostic.
    """

    value: float
    low: float
    high: float
    confidence: float
    method: str
    n: int
    reliable: bool = True
    note: str = ""
    heavy_tail_observed: bool = False
    max_share: float = math.nan
    log_spread: float = math.nan
    renders_needed: int = 0

    def to_dict(self) -> dict[str, object]:
        return {
            "value": self.value,
            "low": self.low,
            "high": self.high,
            "confidence": self.confidence,
            "method": self.method,
            "n": self.n,
            "reliable": self.reliable,
            "note": self.note,
            "heavy_tail_observed": self.heavy_tail_observed,
            "max_share": self.max_share,
            "log_spread": self.log_spread,
            "renders_needed": self.renders_needed,
        }

    def scaled(self, factor: float) -> Interval:
        """The same interval for ``factor * E`` (e.g. the proxy prediction ``E / k``)."""
        return replace(self, value=self.value * factor, low=self.low * factor, high=self.high * factor)


#: Fewest renders each method is meant for; below it the interval is marked unreliable.
MIN_RENDERS = {"normal": 30, "percentile": 20, "bca": 20, "bootstrap-t": 10}
_BOOT = 4000
#: Log-spread up to which :data:`MIN_RENDERS` suffice, and the growth of the
#: renders needed beyond it (decades per unit of log-spread); see :func:`renders_needed`.
_SPREAD_OK = 0.75
_DECADES_PER_SPREAD = 2.4
_MAX_NEEDED = 10**6
_SPREAD_SE = 1.166
#: One value holding more than this share of the sum is reported as an observed heavy tail.
HEAVY_SHARE = 0.25


def log_spread(values: np.ndarray) -> float:
    """Robust spread of ``log(values)``: the interquartile range over 1.349.

    For log-normal values this estimates the log-normal ``sigma`` (the
    right tail's weight: the CV is ``sqrt(exp(sigma^2) - 1)``) from the middle
    half of the sample, so it hardly depends on whether the sample holds the
    rare large values that decide the interval's coverage. Infinite when a
    quarter or more of the values are zero (zero-inflated), NaN for fewer
    than 4 values.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> round(log_spread(rng.lognormal(0.0, 1.5, 4000)), 1)
    1.5
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size < 4:
        return math.nan
    pos = x[x > 0]
    if x.size - pos.size >= 0.25 * x.size:
        return math.inf
    # fewer than a quarter are zero: they lie below the lower quartile, so stand-ins at the smallest positive value do not move it
    q1, q3 = np.quantile(np.log(np.maximum(x, pos.min())), [0.25, 0.75])
    return float((q3 - q1) / 1.349)


def renders_needed(spread: float, *, method: str = "bootstrap-t", n: int | None = None) -> int:
    """Renders an interval by ``method`` needs at a :func:`log_spread` of ``spread``.

    With ``n`` (the number of values ``spread`` was estimated from) the rule
    is applied to the one-standard-error upper bound ``spread (1 + 1.166 /
    sqrt(n))`` (the asymptotic relative SE of an IQR scale estimate), so a
    sample whose middle half happens to look tight is not called enough.

    Calibrated on the studentized bootstrap over log-normal values (300
    seeded trials per cell, 95% intervals): its coverage stayed at 0.93 or
    more at N = 10 up to ``sigma = 0.75``, and fell to 0.86-0.91 at
    ``sigma = 1`` for N <= 40, 0.91-0.93 at 1.25 for N <= 80, 0.85-0.91 at 1.5
    for N <= 160 and 0.78-0.85 at 2 [7]_. The rule: ``MIN_RENDERS[method]``
    up to 0.75, then ``10 ** (1 + 2.4 (spread - 0.75))`` (40 at 1, 160 at 1.25,
    630 at 1.5), capped at a million (also for an infinite spread).

    Examples
    --------
    >>> renders_needed(0.5), renders_needed(1.0), renders_needed(1.5)
    (10, 40, 631)
    """
    check_choice("method", method, MIN_RENDERS)
    base = MIN_RENDERS[method]
    if n is not None and math.isfinite(spread):
        spread = spread * (1.0 + _SPREAD_SE / math.sqrt(max(int(n), 1)))
    if not math.isfinite(spread):
        return base if math.isnan(spread) else _MAX_NEEDED
    if spread <= _SPREAD_OK:
        return base
    need = 10.0 ** (1.0 + _DECADES_PER_SPREAD * (spread - _SPREAD_OK))
    return int(min(_MAX_NEEDED, max(base, math.ceil(need))))


def _normal(x: np.ndarray, confidence: float, rng: np.random.Generator) -> tuple[float, float]:
    from scipy import special  # stdtrit(df, q) is scipy.stats.t.ppf(q, df)

    m, se = x.mean(), x.std(ddof=1) / math.sqrt(len(x))
    t = special.stdtrit(len(x) - 1, 0.5 + confidence / 2)
    return m - t * se, m + t * se


def _resample_means(x: np.ndarray, rng: np.random.Generator, *, with_sd: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    n = len(x)
    means = np.empty(_BOOT)
    sds = np.empty(_BOOT) if with_sd else None
    step = max(1, 2_000_000 // n)
    for start in range(0, _BOOT, step):
        stop = min(_BOOT, start + step)
        idx = rng.integers(0, n, size=(stop - start, n))
        s = x[idx]
        means[start:stop] = s.mean(axis=1)
        if with_sd:
            sds[start:stop] = s.std(axis=1, ddof=1)
    return means, sds


def _percentile(x: np.ndarray, confidence: float, rng: np.random.Generator) -> tuple[float, float]:
    means, _ = _resample_means(x, rng)
    a = (1 - confidence) / 2
    lo, hi = np.quantile(means, [a, 1 - a])
    return float(lo), float(hi)


def _bca(x: np.ndarray, confidence: float, rng: np.random.Generator) -> tuple[float, float]:
    from scipy import special  # ndtri / ndtr are scipy.stats.norm.ppf / cdf

    n = len(x)
    means, _ = _resample_means(x, rng)
    m = x.mean()
    prop = (np.count_nonzero(means < m) + 0.5 * np.count_nonzero(means == m)) / len(means)
    prop = min(max(prop, 1.0 / len(means)), 1 - 1.0 / len(means))
    z0 = special.ndtri(prop)
    jack = (x.sum() - x) / (n - 1)
    d = jack.mean() - jack
    denom = 6.0 * (np.sum(d * d) ** 1.5)
    acc = float(np.sum(d**3) / denom) if denom > 0 else 0.0
    a = (1 - confidence) / 2
    out = []
    for z in (special.ndtri(a), special.ndtri(1 - a)):
        adj = special.ndtr(z0 + (z0 + z) / (1 - acc * (z0 + z)))
        out.append(float(np.quantile(means, adj)))
    return out[0], out[1]


def _bootstrap_t(x: np.ndarray, confidence: float, rng: np.random.Generator) -> tuple[float, float]:
    """Bootstrap-t; resample SDs are floored at ``s / sqrt(N)``.

    Resamples that repeat one value have SD 0 and are the most extreme
    ones (at N = 2 half of them); dropping them, as an undefined ``t``
    would, leaves an interval that ignores exactly those (``[m, m]`` at
    N = 2). The floor keeps them, with a large finite ``t``.
    """
    n = len(x)
    s = x.std(ddof=1)
    m, se = x.mean(), s / math.sqrt(n)
    means, sds = _resample_means(x, rng, with_sd=True)
    ses = np.maximum(sds, s / math.sqrt(n)) / math.sqrt(n)
    t = (means - m) / ses
    a = (1 - confidence) / 2
    tlo, thi = np.quantile(t, [a, 1 - a])
    return float(m - thi * se), float(m - tlo * se)


#: Interval method -> ``f(values, confidence, rng) -> (low, high)`` for the mean.
INTERVAL_METHODS: dict[str, Callable[[np.ndarray, float, np.random.Generator], tuple[float, float]]] = {
    "bootstrap-t": _bootstrap_t,
    "bca": _bca,
    "percentile": _percentile,
    "normal": _normal,
}
_NAMES = {
    "bootstrap-t": "studentized bootstrap (bootstrap-t, resample SD floored at s/sqrt(N)), B=4000",
    "bca": "bias-corrected accelerated bootstrap (BCa), B=4000",
    "percentile": "percentile bootstrap, B=4000",
    "normal": "normal approximation (Student t)",
}


def mean_interval(
    values: np.ndarray,
    *,
    confidence: float = 0.95,
    method: str = "bootstrap-t",
    seed: int = 0,
) -> Interval:
    """The mean of ``values`` with a confidence interval by ``method``.

    Parameters
    ----------
    values
        One number per render (at least 2, all finite).
    confidence
        Coverage of the interval, in (0, 1).
    method
        A key of :data:`INTERVAL_METHODS`. The default, the studentized
        bootstrap, keeps its coverage best on the skewed, heavy-tailed MSE
        values of firefly-prone algorithms.
    seed
        Seed of the bootstrap resampling (results are reproducible).

    Returns
    -------
    Interval
        ``method`` holds the method's full name; ``reliable``/``note`` flag
        too few values for the method or for their spread
        (:func:`renders_needed`); ``heavy_tail_observed`` a sum dominated by
        one value. For non-negative values the lower bound is clamped at 0.

    References
    ----------
    .. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, 1993.

    Examples
    --------
    >>> iv = mean_interval(np.arange(100.0), method="normal")
    >>> round(iv.value, 1), round(iv.low, 2), round(iv.high, 2)
    (49.5, 43.75, 55.25)
    """
    check_choice("method", method, INTERVAL_METHODS)
    confidence = check_probability("confidence", confidence)
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size < 2:
        raise InputError(f"an interval needs at least 2 values; got {x.size}")
    if not np.all(np.isfinite(x)):
        raise InputError("values must be finite")
    m = float(x.mean())
    notes = []
    spread = log_spread(x) if x.min() >= 0 else math.nan
    need = renders_needed(spread, method=method, n=x.size)
    if x.size < MIN_RENDERS[method]:
        notes.append(f"N={x.size} is below the {MIN_RENDERS[method]} renders the {method} interval needs; do not trust it")
    elif x.size < need:
        notes.append(
            f"the values are skewed (log-spread {spread:.2f}): the {method} interval needs about {need} renders for its coverage, "
            f"N={x.size}; add renders"
        )
    total = float(np.abs(x).sum())
    share = float(np.abs(x).max()) / total if total > 0 else math.nan
    heavy = bool(total > 0 and x.size >= 8 and share > HEAVY_SHARE)
    if heavy:
        notes.append(f"heavy tail observed: one render holds {share:.0%} of the total, so the estimate rests on it")
    if np.ptp(x) == 0:
        lo = hi = m
    else:
        lo, hi = INTERVAL_METHODS[method](x, confidence, np.random.default_rng(seed))
    if x.min() >= 0:
        lo = max(lo, 0.0)
    reliable = x.size >= max(MIN_RENDERS[method], need)
    return Interval(
        m, float(lo), float(hi), confidence, _NAMES[method], int(x.size), reliable, "; ".join(notes),
        heavy_tail_observed=heavy, max_share=share, log_spread=spread, renders_needed=int(max(MIN_RENDERS[method], need)),
    )


def expected_mse_interval(
    mse: np.ndarray,
    *,
    confidence: float = 0.95,
    method: str = "bootstrap-t",
    seed: int = 0,
) -> Interval:
    """``E[MSE]``, the mean of the per-render MSE values, with its interval.

    This is the poster's estimate "C" of the MSE expectation [1]_; see
    :func:`mean_interval` for the methods.

    References
    ----------
    .. [1] A. Celarek et al. Quantifying the Error of Light Transport
       Algorithms. CGF 38(4), EGSR 2019.
    """
    x = np.asarray(mse, dtype=np.float64)
    if np.any(x < 0):
        raise InputError("MSE values must be non-negative")
    return mean_interval(x, confidence=confidence, method=method, seed=seed)


def rounding_zero(value: float, scale: float, *, ulps: float = 64.0) -> float:
    """``value``, or ``0.0`` when it is within rounding of zero at ``scale``: ``|value| <= ulps x eps x |scale|``.

    The spread of values that agree to their last bits (identical renders
    reduced in different orders) is rounding, not a measurement: the standard
    deviation of ``sqrt(MSE)`` over such renders comes out as ``2.8e-17``
    where it is 0.

    Examples
    --------
    >>> rounding_zero(2.82e-17, 0.1), rounding_zero(1e-9, 0.1), rounding_zero(0.0, 0.0)
    (0.0, 1e-09, 0.0)
    """
    v = float(value)
    return 0.0 if abs(v) <= ulps * np.finfo(np.float64).eps * abs(float(scale)) else v
