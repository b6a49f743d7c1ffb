"""``E[MSE] x mean render time``: the time-normalised figure of a render set, under its own name.

The headline ``E[MSE]`` of :func:`ese_toolkit.analyze` is the plain MSE. When
every render's time is known, the equal-time figure is reported beside it as

``mse_x_mean_time = mean_n(MSE_n) x mean_n(t_n)``  (unit MSE·s),

the inverse of the efficiency ``1 / (E[MSE] t)`` of :mod:`ese_toolkit.rates`.
It is a product of two means, and the times are noisy too: scaling the
``E[MSE]`` interval by the mean time ignores the times' own noise. Over 300
seeded sets of N = 40 with a 40 % spread of the times, that 95 % interval
covered 20 % of the time when the MSE hardly varies (gamma shape 400) and
89 % when it varies like a chi-square with 8 degrees of freedom (shape 4);
the interval below covered 94.7 % in both (``tests/test_efficiency.py``).
The interval here is the delta method's linearisation of the product, with
``(MSE_n, t_n)`` kept as pairs (so their covariance counts):

``z_n = t_bar MSE_n + E (t_n - t_bar)``, ``mean_n z_n = E t_bar``,

and the mean of ``z`` gets the same interval method as ``E[MSE]``
(:func:`ese_toolkit.stats.mean_interval`).

References
----------
.. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, 1993,
   section 21 (the delta method and the bootstrap of a smooth function of means).
.. [2] P. L'Ecuyer. Efficiency improvement and variance reduction. Proc. Winter
   Simulation Conference, 1994 (efficiency as 1 / (variance x time)).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..stats import Interval, mean_interval

__all__ = ["MSE_TIME_UNIT", "EFFICIENCY_UNIT", "MSE_TIME_ESTIMATOR", "mse_x_mean_time", "efficiency"]

#: Unit of ``E[MSE] x mean time``.
MSE_TIME_UNIT = "MSE\u00b7s"
#: Unit of the efficiency ``1 / (E[MSE] x mean time)``.
EFFICIENCY_UNIT = "1/(MSE\u00b7s)"
#: The estimator and its interval, as named in outputs.
MSE_TIME_ESTIMATOR = (
    "E[MSE] x mean time = mean_n(MSE_n) x mean_n(t_n), MSE raw; interval: delta-method linearisation "
    "z_n = t_bar MSE_n + E[MSE] (t_n - t_bar) over the (MSE_n, t_n) pairs, then"
)


def mse_x_mean_time(mse: np.ndarray, time_s: np.ndarray, *, confidence: float = 0.95, method: str = "bootstrap-t", seed: int = 0) -> Interval:
    """``E[MSE] x mean time`` (MSE·s) with an interval that includes the times' noise.

    Parameters
    ----------
    mse
        The raw per-render MSE values (non-negative).
    time_s
        The per-render times in seconds, same length (positive).
    confidence
        Coverage of the interval.
    method
        Interval method for the mean of the linearised values, a key of
        :data:`ese_toolkit.stats.INTERVAL_METHODS`.
    seed
        Seed of the resampling.

    Returns
    -------
    Interval
        ``value = mean(mse) * mean(time_s)``; ``method`` names the estimator
        and the interval; the lower bound is clamped at 0.

    Raises
    ------
    InputError
        Different lengths, fewer than 2 values, a negative or non-finite MSE,
        or a time that is not positive and finite.

    Examples
    --------
    >>> iv = mse_x_mean_time(np.array([1.0, 3.0, 2.0, 2.0]), np.array([0.5, 0.5, 0.5, 0.5]), method="normal")
    >>> iv.value, round(iv.low, 3), round(iv.high, 3)
    (1.0, 0.35, 1.65)
    """
    m = np.asarray(mse, dtype=np.float64).ravel()
    t = np.asarray(time_s, dtype=np.float64).ravel()
    if m.size != t.size:
        raise InputError(f"mse and time_s must have one value per render; got {m.size} and {t.size}")
    if m.size < 2:
        raise InputError(f"E[MSE] x mean time needs at least 2 renders; got {m.size}")
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise InputError("mse must be finite and non-negative")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise InputError("every render's time must be known and positive (seconds) for E[MSE] x mean time")
    e, tb = float(m.mean()), float(t.mean())
    z = tb * m + e * (t - tb)
    iv = mean_interval(z, confidence=confidence, method=method, seed=seed)
    value = e * tb
    return replace(iv, value=value, low=max(0.0, iv.low), high=max(iv.high, value), method=f"{MSE_TIME_ESTIMATOR} {iv.method}")


def efficiency(interval: Interval) -> tuple[float, float, float]:
    """``(1 / value, 1 / high, 1 / low)`` of an ``E[MSE] x mean time`` interval: the efficiency in 1/(MSE·s), inf for 0."""
    inv = [1.0 / x if x > 0 else math.inf for x in (interval.value, interval.high, interval.low)]
    return inv[0], inv[1], inv[2]
