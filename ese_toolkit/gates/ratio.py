"""The regression gate's core test: the ratio of two expected MSEs (:func:`mse_ratio_test`).

References
----------
.. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12
   (bootstrap-t) and ch. 16 (bootstrap hypothesis tests). Chapman & Hall, 1993.
.. [2] E. Chung, J. P. Romano. Exact and asymptotically robust permutation
   tests. Annals of Statistics 41(2), 2013.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_positive_int, check_probability
from ..errors import InputError

__all__ = ["N_BOOT", "RatioTest", "mse_ratio_test"]


@dataclass(frozen=True)
class RatioTest:
    """Ratio of expected MSEs (candidate / baseline), its interval and one-sided p-values.

    ``p_worse`` tests "the candidate's expected MSE is not higher" (small:
    regression); ``p_better`` the reverse.
    """

    ratio: float
    low: float
    high: float
    confidence: float
    p_worse: float
    p_better: float
    method: str
    n_baseline: int
    n_candidate: int
    baseline: float
    candidate: float
    equal_time: bool


N_BOOT = 4000


def _log_stats(m: np.ndarray, t: np.ndarray | None, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """log(mean m [x mean t]) and its delta-method variance along ``axis``."""
    n = m.shape[axis]
    mm = m.mean(axis=axis)
    vm = m.var(axis=axis, ddof=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = np.log(mm)
        v = vm / (n * mm * mm)
        if t is not None:
            tm = t.mean(axis=axis)
            vt = t.var(axis=axis, ddof=1)
            cov = ((m - np.expand_dims(mm, axis)) * (t - np.expand_dims(tm, axis))).sum(axis=axis) / (n - 1)
            theta = theta + np.log(tm)
            v = v + vt / (n * tm * tm) + 2 * cov / (n * mm * tm)
    return theta, v


def _boot_log(m: np.ndarray, t: np.ndarray | None, rng: np.random.Generator, b: int) -> tuple[np.ndarray, np.ndarray]:
    n = m.size
    th, va = np.empty(b), np.empty(b)
    step = max(1, 1_000_000 // n)
    for s in range(0, b, step):
        e = min(b, s + step)
        idx = rng.integers(0, n, size=(e - s, n))
        th[s:e], va[s:e] = _log_stats(m[idx], None if t is None else t[idx])
    return th, va


def _permutation_t(mb, mc, tb, tc, rng: np.random.Generator, b: int) -> np.ndarray:
    """Studentized log-ratio statistics of ``b`` random relabellings of the pooled renders."""
    nb = mb.size
    pool_m = np.concatenate([mb, mc])
    pool_t = None if tb is None else np.concatenate([tb, tc])
    n = pool_m.size
    out = np.empty(b)
    step = max(1, 1_000_000 // n)
    for s in range(0, b, step):
        e = min(b, s + step)
        perm = np.argsort(rng.random((e - s, n)), axis=1)
        m = pool_m[perm]
        t = None if pool_t is None else pool_t[perm]
        t1, v1 = _log_stats(m[:, :nb], None if t is None else t[:, :nb])
        t2, v2 = _log_stats(m[:, nb:], None if t is None else t[:, nb:])
        with np.errstate(divide="ignore", invalid="ignore"):
            out[s:e] = (t2 - t1) / np.sqrt(v1 + v2)
    return out[np.isfinite(out)]


def mse_ratio_test(
    baseline_mse: np.ndarray,
    candidate_mse: np.ndarray,
    *,
    baseline_time: np.ndarray | None = None,
    candidate_time: np.ndarray | None = None,
    confidence: float = 0.95,
    seed: int = 0,
    n_boot: int = N_BOOT,
) -> RatioTest:
    r"""Studentized bootstrap of ``log(E_c / E_b)`` over two independent render sets.

    ``E`` is ``mean_n MSE_n`` (or ``mean_n MSE_n x mean_n t_n`` when times
    are given: the inverse efficiency of an equal-time comparison). With
    ``theta = log E_c - log E_b`` and its delta-method standard error ``se``,
    each set is resampled independently ``n_boot`` times; ``T* = (theta* -
    theta) / se*``. The interval is ``[theta - q_hi se, theta - q_lo se]``
    (exponentiated) [1]_. The one-sided p-value of "candidate worse" comes
    from a studentized permutation test: the renders of both sets are pooled
    and relabelled at random ``n_boot`` times, and ``p = (1 + #{T_perm >=
    theta / se}) / (n_boot + 1)``. For an unchanged renderer (both sets from
    one distribution) the labels are exchangeable and the test is exact at
    any N, however heavy-tailed the MSE values; studentizing keeps it
    asymptotically valid when only the means are equal [2]_ (a bootstrap-t
    p-value, by contrast, rejects too often on firefly-prone MSE at N = 20).

    References
    ----------
    .. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap,
       ch. 12 and 16. Chapman & Hall, 1993.
    .. [2] E. Chung, J. P. Romano. Exact and asymptotically robust
       permutation tests. Annals of Statistics 41(2), 2013.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = mse_ratio_test(rng.gamma(20, 1 / 20, 60), 2 * rng.gamma(20, 1 / 20, 60))
    >>> 1.7 < r.ratio < 2.3, r.low > 1, r.p_worse < 0.01
    (True, True, True)
    """
    confidence = check_probability("confidence", confidence)
    n_boot = check_positive_int("n_boot", n_boot, minimum=100)
    mb = np.asarray(baseline_mse, dtype=np.float64).ravel()
    mc = np.asarray(candidate_mse, dtype=np.float64).ravel()
    for nm, x in (("baseline", mb), ("candidate", mc)):
        if x.size < 2:
            raise InputError(f"the {nm} needs at least 2 renders; got {x.size}")
        if not np.all(np.isfinite(x)) or np.any(x < 0):
            raise InputError(f"the {nm}'s MSE values must be finite and non-negative")
    equal_time = baseline_time is not None and candidate_time is not None
    tb = tc = None
    if equal_time:
        tb = np.asarray(baseline_time, dtype=np.float64).ravel()
        tc = np.asarray(candidate_time, dtype=np.float64).ravel()
        if tb.shape != mb.shape or tc.shape != mc.shape or not (np.all(tb > 0) and np.all(tc > 0)):
            raise InputError("render times must be positive, one per render")
    eb = float(mb.mean() * (tb.mean() if equal_time else 1.0))
    ec = float(mc.mean() * (tc.mean() if equal_time else 1.0))
    method = f"interval: studentized bootstrap of the log ratio; p-value: studentized permutation test; B={n_boot}, seed={seed}"
    args = (int(mb.size), int(mc.size), eb, ec, equal_time)
    if eb == 0 or ec == 0:
        if eb == ec:
            return RatioTest(1.0, 1.0, 1.0, confidence, 1.0, 1.0, method + " (both zero)", *args)
        if eb == 0:
            return RatioTest(math.inf, math.inf, math.inf, confidence, 0.0, 1.0, method + " (baseline zero)", *args)
        return RatioTest(0.0, 0.0, 0.0, confidence, 1.0, 0.0, method + " (candidate zero)", *args)
    thb, vb = _log_stats(mb, tb)
    thc, vc = _log_stats(mc, tc)
    theta = float(thc - thb)
    se = math.sqrt(max(float(vb + vc), 0.0))
    ratio = math.exp(theta)
    if se == 0:
        pw = 0.0 if theta > 0 else 1.0
        pb = 0.0 if theta < 0 else 1.0
        return RatioTest(ratio, ratio, ratio, confidence, pw, pb, method + " (no spread)", *args)
    rng = np.random.default_rng(seed)
    bb, bvb = _boot_log(mb, tb, rng, n_boot)
    bc, bvc = _boot_log(mc, tc, rng, n_boot)
    bse = np.sqrt(bvb + bvc)
    ok = bse > 0
    tstar = (bc[ok] - bb[ok] - theta) / bse[ok]
    a = (1 - confidence) / 2
    qlo, qhi = np.quantile(tstar, [a, 1 - a])
    tperm = _permutation_t(mb, mc, tb, tc, rng, n_boot)
    tobs = theta / se
    b = tperm.size
    pw = (1 + np.count_nonzero(tperm >= tobs - 1e-12)) / (b + 1)
    pb = (1 + np.count_nonzero(tperm <= tobs + 1e-12)) / (b + 1)
    return RatioTest(ratio, math.exp(theta - qhi * se), math.exp(theta - qlo * se), confidence, float(pw), float(pb), method, *args)
