r"""The rate fit: ``E[MSE] = C b^{-beta}`` by weighted least squares on the log scale.

Each set ``i`` (budget ``b_i``, ``n_i`` independent renders with MSE values
``m_{i,1..n_i}``) gives ``y_i = log mean(m_i) + v_i / 2`` with the delta-method variance

.. math::

    v_i = \operatorname{Var}(y_i) \approx \frac{s_i^2}{n_i \bar m_i^2},

``s_i^2`` the sample variance (N-1) of its MSE values; the ``v_i / 2`` term
is the second-order correction of the log's bias (Jensen), which matters for
the heavy-tailed MSE values of small budgets. The line
``y = log C - beta log b`` is fitted with weights ``w_i = 1 / Var(y_i)``;
``se(beta) = (sum_i w_i (x_i - x_w)^2)^{-1/2}`` is the known-variance WLS
standard error.

The interval of ``beta`` resamples the renders within each set (the sets are
independent), ``B`` times, and refits each replicate with its own weights:

- ``"bootstrap-t"`` (default): studentized bootstrap; ``t* = (beta* -
  beta) / se*``, interval ``[beta - q_{1-a} se, beta - q_a se]``, and the
  p-value of ``beta = beta_0`` as the two-sided tail of ``t*`` at
  ``(beta - beta_0) / se`` [1]_;
- ``"percentile"``: the quantiles of ``beta*``; the p-value inverts it
  (``2 min(P(beta* <= beta_0), P(beta* >= beta_0))``).

The same machinery gives the interval of any smooth function of the sets'
means (the proxy check's ratios, :mod:`.proxy`).

References
----------
.. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12-13
   and 16 (bootstrap-t, percentile interval, bootstrap tests). Chapman &
   Hall, 1993.
.. [2] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._validate import check_choice, check_probability
from ..errors import InputError

__all__ = [
    "RATE_INTERVALS",
    "BOOTSTRAP_REPLICATES",
    "wls_line",
    "log_mean_variance",
    "SetReplicates",
    "resample_sets",
    "bootstrap_interval",
    "RateFit",
    "fit_rate",
]

#: Interval method -> its full name (as written into the outputs).
RATE_INTERVALS: dict[str, str] = {
    "bootstrap-t": "studentized bootstrap (bootstrap-t), B={b}, renders resampled within sets (sets independent)",
    "percentile": "percentile bootstrap, B={b}, renders resampled within sets (sets independent)",
}
#: Default number of bootstrap replicates.
BOOTSTRAP_REPLICATES = 2000
#: Variances below this fraction of the squared mean are raised to it (a set of identical values).
_VAR_FLOOR = 1e-12


def wls_line(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares line ``y = a + s x``: ``(a, s, se(s))``, over the last axis.

    ``w`` are inverse variances; ``se(s) = (sum w (x - x_w)^2)^{-1/2}`` is
    the standard error for known variances. Leading axes of ``y`` and ``w``
    are independent fits (e.g. bootstrap replicates).

    Examples
    --------
    >>> a, s, se = wls_line(np.array([0.0, 1, 2]), np.array([1.0, 3, 5]), np.ones(3))
    >>> float(a), float(s), round(float(se), 4)
    (1.0, 2.0, 0.7071)
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    w = np.broadcast_to(np.asarray(w, dtype=np.float64), y.shape)
    sw = w.sum(axis=-1)
    xb = (w * x).sum(axis=-1) / sw
    yb = (w * y).sum(axis=-1) / sw
    dx = x - xb[..., None]
    sxx = (w * dx * dx).sum(axis=-1)
    slope = (w * dx * (y - yb[..., None])).sum(axis=-1) / sxx
    return yb - slope * xb, slope, 1.0 / np.sqrt(sxx)


def log_mean_variance(mean: np.ndarray, var: np.ndarray, n: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    """``(log mean + v / 2, v)``, ``v = var / (n mean^2)``: the bias-corrected log of a sample mean and its delta-method variance.

    ``E[log m] = log mu - v / 2 + O(n^-2)`` (second-order delta method), so
    adding ``v / 2`` removes the first-order bias, which for heavy-tailed
    MSE values at small budgets (large ``v``) would flatten the fitted rate.
    """
    mean = np.asarray(mean, dtype=np.float64)
    var = np.maximum(np.asarray(var, dtype=np.float64), _VAR_FLOOR * mean * mean)
    v = var / (np.asarray(n, dtype=np.float64) * mean * mean)
    return np.log(mean) + 0.5 * v, v


@dataclass(frozen=True)
class SetReplicates:
    """Means and variances (N-1) of each set's columns: the data (``mean``, ``var``: ``S x C``) and ``B`` resamples (``B x S x C``)."""

    n: np.ndarray
    mean: np.ndarray
    var: np.ndarray
    boot_mean: np.ndarray
    boot_var: np.ndarray


def resample_sets(columns: Sequence[np.ndarray], *, n_boot: int = BOOTSTRAP_REPLICATES, seed: int = 0) -> SetReplicates:
    """Resample the rows (renders) of each set's ``n_i x C`` array independently, ``n_boot`` times.

    Every column of a set is resampled with the same render indices, so the
    MSE and the band powers of one replicate come from the same renders.
    """
    rng = np.random.default_rng(seed)
    cols = [np.asarray(c, dtype=np.float64).reshape(len(c), -1) for c in columns]
    s, c = len(cols), cols[0].shape[1]
    bm = np.empty((n_boot, s, c))
    bv = np.empty((n_boot, s, c))
    for i, x in enumerate(cols):
        n = len(x)
        step = max(1, 2_000_000 // (n * c))
        for b0 in range(0, n_boot, step):
            b1 = min(n_boot, b0 + step)
            r = x[rng.integers(0, n, size=(b1 - b0, n))]
            bm[b0:b1, i] = r.mean(axis=1)
            bv[b0:b1, i] = r.var(axis=1, ddof=1)
    mean = np.stack([x.mean(axis=0) for x in cols])
    var = np.stack([x.var(axis=0, ddof=1) for x in cols])
    return SetReplicates(np.array([len(x) for x in cols]), mean, var, bm, bv)


def bootstrap_interval(
    theta: float,
    se: float,
    boot_theta: np.ndarray,
    boot_se: np.ndarray,
    *,
    confidence: float,
    method: str,
    null: float,
) -> tuple[float, float, float]:
    """``(low, high, p)``: the bootstrap interval of ``theta`` and the two-sided p-value of ``theta = null``."""
    a = (1.0 - confidence) / 2.0
    ok = np.isfinite(boot_theta) & np.isfinite(boot_se) & (boot_se > 0)
    bt, bs = boot_theta[ok], boot_se[ok]
    if bt.size < 10:
        return float("nan"), float("nan"), float("nan")
    if method == "percentile":
        lo, hi = np.quantile(bt, [a, 1 - a])
        below, above = np.count_nonzero(bt <= null), np.count_nonzero(bt >= null)
    else:
        t = (bt - theta) / bs
        qlo, qhi = np.quantile(t, [a, 1 - a])
        lo, hi = theta - qhi * se, theta - qlo * se
        t0 = (theta - null) / se
        below, above = np.count_nonzero(t <= t0), np.count_nonzero(t >= t0)
    p = min(1.0, 2.0 * (min(below, above) + 1) / (bt.size + 1))
    return float(lo), float(hi), float(p)


@dataclass(frozen=True)
class RateFit:
    """``beta`` of one fit with its interval (``low``, ``high``), ``p_rate_one``, the WLS ``se`` and the intercept ``log_c``."""

    value: float
    low: float
    high: float
    p_rate_one: float
    se: float
    log_c: float


def fit_rate(
    budgets: np.ndarray,
    reps: SetReplicates,
    *,
    column: int = 0,
    confidence: float = 0.95,
    method: str = "bootstrap-t",
) -> RateFit:
    """``beta`` of ``mean = C b^{-beta}`` for one column of :func:`resample_sets`, with its interval and the p-value of ``beta = 1``.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> b = np.array([1.0, 4.0, 16.0, 64.0])
    >>> sets = [rng.exponential(1.0 / bb, 64) for bb in b]
    >>> r = fit_rate(b, resample_sets(sets, n_boot=500))
    >>> bool(r.low < 1.0 < r.high)
    True
    """
    check_choice("method", method, RATE_INTERVALS)
    confidence = check_probability("confidence", confidence)
    x = np.log(np.asarray(budgets, dtype=np.float64))
    if np.ptp(x) == 0:
        raise InputError("a rate needs at least 2 different budgets")
    m, v = reps.mean[:, column], reps.var[:, column]
    if not np.all(m > 0):
        raise InputError("a set has E[MSE] = 0 (renders equal to the reference): no rate to fit")
    y, vy = log_mean_variance(m, v, reps.n)
    a, s, se = wls_line(x, y, 1.0 / vy)
    bm, bv = reps.boot_mean[:, :, column], reps.boot_var[:, :, column]
    with np.errstate(divide="ignore", invalid="ignore"):
        by, bvy = log_mean_variance(bm, bv, reps.n)
        _, bs, bse = wls_line(x, by, 1.0 / bvy)
    beta, bbeta = -float(s), -bs
    lo, hi, p = bootstrap_interval(beta, float(se), bbeta, bse, confidence=confidence, method=method, null=1.0)
    return RateFit(beta, lo, hi, p, float(se), float(a))
