r"""The proxy checked: does the smallest budget's set predict the larger ones?

The proxy algorithm of Celarek et al. [1]_ predicts, from renders at budget
``b_0`` alone, the expected MSE at budget ``b`` of an unbiased algorithm:
``E_pred(b) = E(b_0) b_0 / b``. For every larger set this module reports
``ratio = E_measured / E_pred`` with its interval; the interval excluding 1
means the prediction fails there (bias showing at long budgets, correlated
samples, a rate other than ``1/b``).

The interval is that of the log ratio ``log E_b - log E_0 + log(b / b_0)``
(each log bias-corrected as in :func:`.fit.log_mean_variance`; delta-method
standard error ``sqrt(Var(log E_b) + Var(log E_0))``, the sets independent),
by the bootstrap of :mod:`.fit` with renders resampled within
each set, mapped back by ``exp``.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .fit import SetReplicates, bootstrap_interval, log_mean_variance

__all__ = ["ProxyRatio", "proxy_check"]


@dataclass(frozen=True)
class ProxyRatio:
    """Measured/predicted ``E[MSE]`` of one set: ``predicted``, ``ratio`` with ``low``/``high``, ``p`` (of ratio = 1), ``excludes_one``."""

    predicted: float
    ratio: float
    low: float
    high: float
    p: float

    @property
    def excludes_one(self) -> bool:
        return bool(self.low > 1.0 or self.high < 1.0)


def proxy_check(budgets: np.ndarray, reps: SetReplicates, *, confidence: float = 0.95, method: str = "bootstrap-t") -> list[ProxyRatio | None]:
    """One :class:`ProxyRatio` per set (``None`` for the smallest-budget set itself, and sets at its budget).

    Examples
    --------
    >>> from ese_toolkit.rates.fit import resample_sets
    >>> rng = np.random.default_rng(2)
    >>> b = np.array([1.0, 8.0])
    >>> r = proxy_check(b, resample_sets([rng.exponential(1.0 / x, 100) for x in b], n_boot=500))
    >>> r[0] is None, bool(r[1].low < 1 < r[1].high)
    (True, True)
    """
    b = np.asarray(budgets, dtype=np.float64)
    i0 = int(np.argmin(b))
    y, vy = log_mean_variance(reps.mean[:, 0], reps.var[:, 0], reps.n)
    with np.errstate(divide="ignore", invalid="ignore"):
        by, bvy = log_mean_variance(reps.boot_mean[:, :, 0], reps.boot_var[:, :, 0], reps.n)
    out: list[ProxyRatio | None] = []
    for i in range(len(b)):
        if b[i] <= b[i0]:
            out.append(None)
            continue
        shift = math.log(b[i] / b[i0])
        theta = float(y[i] - y[i0] + shift)
        se = math.sqrt(float(vy[i] + vy[i0]))
        bt = by[:, i] - by[:, i0] + shift
        bs = np.sqrt(bvy[:, i] + bvy[:, i0])
        lo, hi, p = bootstrap_interval(theta, se, bt, bs, confidence=confidence, method=method, null=0.0)
        predicted = float(reps.mean[i0, 0] * b[i0] / b[i])
        out.append(ProxyRatio(predicted, float(reps.mean[i, 0]) / predicted, math.exp(lo), math.exp(hi), p))
    return out
