"""The regression gate's core test: the ratio of two expected MSEs (:func:`mse_ratio_test`).

References
----------
.. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12
   (bootstrap-t) and ch. 16 (bootstrap hypothesis tests). Chapman & Hall, 1993.
.. [2] P. Hall, S. R. Wilson. Two guidelines for bootstrap hypothesis
   testing. Biometrics 47(2), 1991 (resample the pivot, centred at the estimate).
.. [3] E. Chung, J. P. Romano. Exact and asymptotically robust permutation
   tests. Annals of Statistics 41(2), 2013.
.. [4] A. C. Davison, D. V. Hinkley. Bootstrap Methods and their
   Application, ch. 2-3 (a ratio of means of paired observations,
   resampled as pairs; the delta-method variance for the studentized
   interval). Cambridge University Press, 1997.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_positive_int, check_probability
from ..errors import InputError
from ..stats import HEAVY_SHARE, log_spread, renders_needed

__all__ = ["N_BOOT", "RATIO_METHOD", "SHAPE_ALPHA", "COMPARE_VERDICTS", "RatioTest", "SideTail", "mse_ratio_test", "side_tail", "shape_test", "ratio_verdict"]

#: Bootstrap replicates of :func:`mse_ratio_test` by default.
N_BOOT = 4000
#: The name of the test, as written into results.
RATIO_METHOD = (
    "interval: studentized bootstrap (bootstrap-t) of the log ratio, each set resampled independently; "
    "p-value: the larger of that bootstrap-t's and a studentized permutation test's (valid when either is)"
)
#: Below this :func:`shape_test` p-value the two sets' shapes count as different (see :func:`ratio_verdict`).
SHAPE_ALPHA = 0.01


@dataclass(frozen=True)
class SideTail:
    """How far one side's per-render values can be trusted (:func:`side_tail`).

    ``log_spread``: :func:`ese_toolkit.stats.log_spread`; ``renders_needed``:
    :func:`ese_toolkit.stats.renders_needed` at its point estimate (not at
    the one-SE upper bound the intervals use: real renderers' MSE has a
    log-spread of 0.4-0.7, measured on Mitsuba's Cornell box at 1 spp and the
    toy path tracer, and the upper bound called about one unchanged CI run
    in five inconclusive there);
    ``max_share``: the largest value's share of the sum; ``heavy_tail_observed``:
    ``max_share > HEAVY_SHARE`` (one render carries the mean); ``reliable``:
    ``n >= renders_needed``.
    """

    n: int
    log_spread: float
    renders_needed: int
    max_share: float
    heavy_tail_observed: bool
    reliable: bool

    def to_dict(self) -> dict[str, object]:
        return {k: getattr(self, k) for k in ("n", "log_spread", "renders_needed", "max_share", "heavy_tail_observed", "reliable")}


def side_tail(values: np.ndarray) -> SideTail:
    """The tail diagnostics of one set of per-render values (MSE, or MSE x time).

    Examples
    --------
    >>> side_tail(np.random.default_rng(0).gamma(20, 0.05, 40)).reliable
    True
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    spread = log_spread(x)
    need = renders_needed(spread)
    total = float(x.sum())
    share = float(x.max() / total) if total > 0 else math.nan
    heavy = bool(x.size >= 8 and total > 0 and share > HEAVY_SHARE)
    return SideTail(int(x.size), spread, int(need), share, heavy, bool(x.size >= need))


@dataclass(frozen=True)
class RatioTest:
    """Ratio of expected MSEs (candidate / baseline), its interval and one-sided p-values.

    ``p_worse`` tests "the candidate's expected MSE is not higher" (small:
    regression); ``p_better`` the reverse; each is the larger of the
    bootstrap-t and the studentized permutation p-values
    (``p_worse_bootstrap``, ``p_worse_permutation``). ``baseline_tail``,
    ``candidate_tail``: :class:`SideTail` of each side's values;
    ``shape_p``: :func:`shape_test`.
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
    baseline_tail: SideTail | None = None
    candidate_tail: SideTail | None = None
    shape_p: float = math.nan
    p_worse_bootstrap: float = math.nan
    p_worse_permutation: float = math.nan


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


def shape_test(baseline: np.ndarray, candidate: np.ndarray) -> float:
    """p-value of "both sets' values have the same shape" (up to scale).

    The two-sample Kolmogorov-Smirnov test on each set divided by its median
    (rank-based, so the same on a log scale): a change of scale only (a
    renderer twice as noisy everywhere) leaves it uniform; a change of tail
    (fireflies, a heavier per-render spread) rejects.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> shape_test(rng.gamma(20, 1, 40), 3 * rng.gamma(20, 1, 40)) > 0.05
    True
    >>> shape_test(rng.gamma(20, 1, 40), rng.lognormal(0, 1.6, 40)) < 0.01
    True
    """
    b = np.asarray(baseline, dtype=np.float64).ravel()
    c = np.asarray(candidate, dtype=np.float64).ravel()
    mb, mc = np.median(b), np.median(c)
    if mb <= 0 or mc <= 0:
        return math.nan
    if b.size == c.size and 0 < b.size <= 10_000:
        return _ks_equal_sizes(b / mb, c / mc)
    from scipy import stats

    return float(stats.ks_2samp(b / mb, c / mc).pvalue)


def _ks_equal_sizes(x: np.ndarray, y: np.ndarray) -> float:
    """Exact two-sided two-sample KS p-value for two samples of one size ``n``, as ``scipy.stats.ks_2samp`` computes it.

    ``P(D >= h/n) = 2 A0 (1 - A1 (1 - A2 (...)))``, the alternating sum of
    ``binom(2n, n - k h) / binom(2n, n)`` in Horner form (scipy's
    ``_compute_prob_outside_square``, the same operations), so that the
    default path of ``compare`` does not import ``scipy.stats``.
    """
    n = x.size
    x, y = np.sort(x), np.sort(y)
    both = np.concatenate([x, y])
    diff = np.searchsorted(x, both, side="right") / n - np.searchsorted(y, both, side="right") / n
    d = max(float(np.clip(-diff.min(), 0, 1)), float(diff.max()))
    h = int(np.round(d * n))
    if h == 0:
        return 1.0
    p = 0.0
    k = n // h
    while k >= 0:
        p1 = 1.0
        for j in range(h):
            p1 = (n - k * h - j) * p1 / (n + k * h + j + 1)
        p = p1 * (1.0 - p)
        k -= 1
    return float(np.clip(2 * p, 0, 1))


def _pvalues(tstar: np.ndarray, tobs: float) -> tuple[float, float]:
    b = tstar.size
    return float((1 + np.count_nonzero(tstar >= tobs - 1e-12)) / (b + 1)), float((1 + np.count_nonzero(tstar <= tobs + 1e-12)) / (b + 1))


def _check_side(name: str, x: np.ndarray) -> np.ndarray:
    if x.size < 2:
        raise InputError(f"the {name} needs at least 2 renders; got {x.size}")
    if not np.all(np.isfinite(x)) or np.any(x < 0):
        raise InputError(f"the {name}'s MSE values must be finite and non-negative")
    return x


def _times(tb, tc, mb: np.ndarray, mc: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    if tb is None or tc is None:
        return None, None
    tb = np.asarray(tb, dtype=np.float64).ravel()
    tc = np.asarray(tc, dtype=np.float64).ravel()
    if tb.shape != mb.shape or tc.shape != mc.shape or not (np.all(tb > 0) and np.all(tc > 0)):
        raise InputError("render times must be positive, one per render")
    return tb, tc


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
    r"""The ratio ``E_c / E_b`` of two independent render sets' expected MSEs: interval and one-sided tests.

    ``E`` is ``mean_n MSE_n`` (or ``mean_n MSE_n x mean_n t_n`` when times are given: the inverse efficiency
    of an equal-time comparison). With ``theta = log E_c - log E_b`` and its delta-method standard error ``se``:

    - Interval: each set is resampled independently ``n_boot`` times and
      ``T* = (theta* - theta) / se*`` (each side's resample variance floored
      at its observed one over N, so that resamples repeating one value keep
      a finite ``T*``); ``[theta - q_hi se, theta - q_lo se]`` exponentiated
      [1]_.
    - p-values of "candidate worse" (H0: ``theta <= 0``) and the mirror
      image, from two studentized tests of ``theta / se``: the bootstrap-t
      above (the pivot's bootstrap distribution, centred at the estimate
      [2]_), valid when the two MSE distributions differ in shape; and a
      permutation test (the pooled renders relabelled ``n_boot`` times),
      exact for an unchanged renderer at any N however heavy-tailed its MSE,
      but not when only the means agree [3]_ (measured: 24% wrong verdicts
      at N = 40, alpha 0.05, heavy against light tails). The reported
      p-value is the larger of the two, so it is valid whenever either test
      is: exact for an unchanged renderer, asymptotically valid for
      different shapes. (The bootstrap-t alone rejects 3-6 times too often at alpha = 0.005 on skewed
      MSE at N = 32-40, e.g. the toy path tracer against itself.)

    - Equal time (times given): a render's ``(MSE_n, t_n)`` is one unit.
      ``theta`` adds ``log mean t``; ``se^2`` adds ``var(t) / (N tbar^2)``
      and ``2 cov(MSE, t) / (N mbar tbar)`` (the delta method for
      ``log(mbar tbar)``); the bootstrap draws render indices and takes both
      values of each, and the permutation test relabels whole pairs, so the
      interval and both p-values carry the times' own noise and their
      correlation with the MSE [4]_. The permutation test stays exact for two
      sides whose ``(MSE, time)`` pairs have one distribution; when they
      differ (4 against 16 spp at proportional times) the bootstrap-t
      carries the verdict (measured: 0.015 and 0.010 wrong verdicts of 200
      at alpha 0.01, ``benchmarks/calibrate_compare.py --only timing``).

    On very skewed values any test of the mean is off at small N; :class:`SideTail` of each side and
    :func:`shape_test` say when (:func:`ratio_verdict` turns such verdicts into "inconclusive").

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = mse_ratio_test(rng.gamma(20, 1 / 20, 60), 2 * rng.gamma(20, 1 / 20, 60))
    >>> 1.7 < r.ratio < 2.3, r.low > 1, r.p_worse < 0.01
    (True, True, True)
    """
    confidence = check_probability("confidence", confidence)
    n_boot = check_positive_int("n_boot", n_boot, minimum=100)
    mb = _check_side("baseline", np.asarray(baseline_mse, dtype=np.float64).ravel())
    mc = _check_side("candidate", np.asarray(candidate_mse, dtype=np.float64).ravel())
    tb, tc = _times(baseline_time, candidate_time, mb, mc)
    equal_time = tb is not None
    eb = float(mb.mean() * (tb.mean() if equal_time else 1.0))
    ec = float(mc.mean() * (tc.mean() if equal_time else 1.0))
    method = f"{RATIO_METHOD}; B={n_boot}, seed={seed}"
    tails = (side_tail(mb * tb.mean() if equal_time else mb), side_tail(mc * tc.mean() if equal_time else mc))
    args = (int(mb.size), int(mc.size), eb, ec, equal_time, *tails)
    if eb == 0 or ec == 0:
        return _zero_side(eb, ec, confidence, method, args)
    thb, vb = _log_stats(mb, tb)
    thc, vc = _log_stats(mc, tc)
    theta = float(thc - thb)
    se = math.sqrt(max(float(vb + vc), 0.0))
    ratio = math.exp(theta)
    if se == 0:
        pw = 0.0 if theta > 0 else 1.0
        pb = 0.0 if theta < 0 else 1.0
        return RatioTest(ratio, ratio, ratio, confidence, pw, pb, method + " (no spread)", *args)
    return _studentized((mb, tb, float(vb)), (mc, tc, float(vc)), theta, se, confidence=confidence, seed=seed, n_boot=n_boot, method=method,
                        args=args)


def _zero_side(eb: float, ec: float, confidence: float, method: str, args: tuple) -> RatioTest:
    """The test when a side's ``E`` is zero: the ratio is 1, infinite or 0, without resampling."""
    if eb == ec:
        return RatioTest(1.0, 1.0, 1.0, confidence, 1.0, 1.0, method + " (both zero)", *args)
    if eb == 0:
        return RatioTest(math.inf, math.inf, math.inf, confidence, 0.0, 1.0, method + " (baseline zero)", *args)
    return RatioTest(0.0, 0.0, 0.0, confidence, 1.0, 0.0, method + " (candidate zero)", *args)


def _studentized(base: tuple, cand: tuple, theta: float, se: float, *, confidence: float, seed: int, n_boot: int, method: str,
                 args: tuple) -> RatioTest:
    """The bootstrap-t interval and the larger of the bootstrap-t and permutation p-values (:func:`mse_ratio_test`).

    ``base``, ``cand``: ``(MSE, times or None, delta-method variance of log E)`` of each side.
    """
    (mb, tb, vb), (mc, tc, vc) = base, cand
    rng = np.random.default_rng(seed)
    bb, bvb = _boot_log(mb, tb, rng, n_boot)
    bc, bvc = _boot_log(mc, tc, rng, n_boot)
    bse = np.sqrt(np.maximum(bvb, vb / mb.size) + np.maximum(bvc, vc / mc.size))
    tstar = (bc - bb - theta) / bse
    tstar = tstar[np.isfinite(tstar)]
    a = (1 - confidence) / 2
    qlo, qhi = np.quantile(tstar, [a, 1 - a])
    tobs = theta / se
    pw_boot, pb_boot = _pvalues(tstar, tobs)
    pw_perm, pb_perm = _pvalues(_permutation_t(mb, mc, tb, tc, rng, n_boot), tobs)
    return RatioTest(
        math.exp(theta), math.exp(theta - qhi * se), math.exp(theta - qlo * se), confidence, max(pw_boot, pw_perm), max(pb_boot, pb_perm),
        method, *args, shape_p=shape_test(mb, mc), p_worse_bootstrap=pw_boot, p_worse_permutation=pw_perm,
    )

#: The verdicts of the regression gate.
COMPARE_VERDICTS = ("pass", "regression", "improvement", "inconclusive")


def _add_renders(role: str, t: SideTail) -> str:
    return (
        f"the {role}'s per-render values are too skewed for {t.n} renders (log-spread {t.log_spread:.2f}): "
        f"about {t.renders_needed} renders are needed for a calibrated verdict; add renders"
    )


def ratio_verdict(test: RatioTest, alpha: float) -> tuple[str, str]:
    """The verdict of :func:`mse_ratio_test` at level ``alpha``, and why.

    ``"regression"`` when ``p_worse < alpha``, ``"improvement"`` when
    ``p_better < alpha``, else ``"pass"``. When the two sets' shapes differ
    (``shape_p < SHAPE_ALPHA``) the p-value rests on the bootstrap-t, and a
    verdict that a missed tail could have produced is ``"inconclusive"``
    instead: a side whose values are too skewed for its N (``not
    SideTail.reliable``) has most likely missed part of its right tail, so
    its mean is low. A baseline like that makes a regression untrustworthy;
    a candidate like that makes a pass or an improvement untrustworthy (it
    could hide the fireflies a change added). The reverse verdicts stay,
    since a missed tail only works against them. Sets of the same shape are
    judged by the permutation test, which is exact for them.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> light = rng.gamma(50, 0.02, 40)
    >>> ratio_verdict(mse_ratio_test(light, rng.lognormal(-1.28, 1.6, 40)), 0.05)[0]
    'inconclusive'
    """
    alpha = check_probability("alpha", alpha)
    if test.p_worse < alpha:
        verdict = "regression"
    elif test.p_better < alpha:
        verdict = "improvement"
    else:
        verdict = "pass"
    if not test.shape_p < SHAPE_ALPHA:
        return verdict, ""
    b, c = test.baseline_tail, test.candidate_tail
    shapes = f"the two sets' MSE distributions differ in shape (KS p = {test.shape_p:.2g}) and "
    if verdict == "regression" and b is not None and not b.reliable:
        return "inconclusive", shapes + _add_renders("baseline", b) + " (its mean is likely low, which alone can look like a regression)"
    if verdict != "regression" and c is not None and not c.reliable:
        return "inconclusive", shapes + _add_renders("candidate", c) + f" (its mean is likely low, which alone can look like a {verdict})"
    return verdict, ""
