"""The regression gate's core test: the ratio of two expected MSEs (:func:`mse_ratio_test`).

References
----------
.. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12
   (bootstrap-t) and ch. 16 (bootstrap hypothesis tests). Chapman & Hall, 1993.
.. [2] P. Hall, S. R. Wilson. Two guidelines for bootstrap hypothesis
   testing. Biometrics 47(2), 1991 (resample the pivot, centred at the estimate).
.. [3] E. Chung, J. P. Romano. Exact and asymptotically robust permutation
   tests. Annals of Statistics 41(2), 2013.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_positive_int, check_probability
from ..errors import InputError
from ..stats import HEAVY_SHARE, log_spread, renders_needed

__all__ = ["N_BOOT", "RATIO_METHOD", "COMPARE_VERDICTS", "RatioTest", "SideTail", "mse_ratio_test", "side_tail", "ratio_verdict"]

#: Bootstrap replicates of :func:`mse_ratio_test` by default.
N_BOOT = 4000
#: The name of the test, as written into results.
RATIO_METHOD = "studentized bootstrap (bootstrap-t) of the log ratio, each set resampled independently"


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
    regression); ``p_better`` the reverse. ``baseline_tail``,
    ``candidate_tail``: :class:`SideTail` of each side's values.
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
    r"""Studentized bootstrap of ``log(E_c / E_b)`` over two independent render sets.

    ``E`` is ``mean_n MSE_n`` (or ``mean_n MSE_n x mean_n t_n`` when times
    are given: the inverse efficiency of an equal-time comparison). With
    ``theta = log E_c - log E_b`` and its delta-method standard error ``se``,
    each set is resampled independently ``n_boot`` times and
    ``T* = (theta* - theta) / se*`` (each side's resample variance floored
    at its observed one over N, so that resamples repeating one value keep a
    finite ``T*`` instead of being dropped). The interval is ``[theta - q_hi
    se, theta - q_lo se]`` exponentiated [1]_; the one-sided p-value of
    "candidate worse" (H0: ``theta <= 0``) is ``(1 + #{T* >= theta / se}) /
    (n_boot + 1)``, the bootstrap of the pivot centred at the estimate [2]_,
    and ``p_better`` the mirror image.

    Resampling each side on its own keeps the test valid when the two MSE
    distributions differ in shape (a heavy-tailed side against a light one
    at equal means), where a permutation test of exchangeability is not
    (studentizing makes it only asymptotically valid [3]_; measured: 24%
    wrong verdicts at N = 40, alpha 0.05). On very skewed values any test of
    the mean is off at small N; :class:`SideTail` of each side says when
    (used by :func:`ese_toolkit.gates.compare` for "inconclusive").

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
    bse = np.sqrt(np.maximum(bvb, float(vb) / mb.size) + np.maximum(bvc, float(vc) / mc.size))
    tstar = (bc - bb - theta) / bse
    tstar = tstar[np.isfinite(tstar)]
    a = (1 - confidence) / 2
    qlo, qhi = np.quantile(tstar, [a, 1 - a])
    tobs = theta / se
    b = tstar.size
    pw = (1 + np.count_nonzero(tstar >= tobs)) / (b + 1)
    pb = (1 + np.count_nonzero(tstar <= tobs)) / (b + 1)
    return RatioTest(ratio, math.exp(theta - qhi * se), math.exp(theta - qlo * se), confidence, float(pw), float(pb), method, *args)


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
    ``p_better < alpha``, else ``"pass"``; a verdict that a missed tail
    could have produced is ``"inconclusive"`` instead. A side whose values
    are too skewed for its N (``not SideTail.reliable``) has most likely
    missed part of its right tail, so its mean is low: a baseline like that
    makes a regression untrustworthy, a candidate like that makes a pass or
    an improvement untrustworthy (it could hide the fireflies a change
    added). The reverse verdicts stay, since a missed tail only works
    against them.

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
    b, c = test.baseline_tail, test.candidate_tail
    if verdict == "regression" and b is not None and not b.reliable:
        return "inconclusive", _add_renders("baseline", b) + " (its mean is likely low, which alone can look like a regression)"
    if verdict != "regression" and c is not None and not c.reliable:
        return "inconclusive", _add_renders("candidate", c) + f" (its mean is likely low, which alone can look like a {verdict})"
    return verdict, ""
