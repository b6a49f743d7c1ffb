"""What the regression gate compares (equal samples or equal time), the time ratio, and the timing warnings.

The mode (:func:`comparison_mode`)
----------------------------------
- **Equal samples** (metric ``E[MSE]``) when both sides' samples per pixel
  are known (header, sidecar or file name) and equal (within
  :data:`SPP_RTOL`), or when either side lacks a render's time: at the same
  spp the renderer's noise is what changed, and wall-clock times from two
  runs (other machine, load or build) would only add their own noise and
  any systematic difference between the runs.
- **Equal time** (metric ``E[MSE] x mean time``, the inverse efficiency)
  when the spp differ or are unknown and both sides know every render's
  time, or when asked for (``equal_time=True``).

The time ratio (:func:`time_ratio`) is always reported on its own when both
sides have times, named "timing measured in two runs": the ratio of mean
render times, candidate / baseline, with the studentized bootstrap interval
of :func:`~ese_toolkit.gates.ratio.mse_ratio_test` (each side resampled on
its own) [1]_.

Warnings (:func:`timing_warnings`): a side's times spread widely
(coefficient of variation over :data:`CV_WARN`); the mean time differs at
the same spp; and, whenever equal time decides, that the two sides' times
come from two runs (no host or date is recorded with a render's time, so
they cannot be shown to come from one job on one machine;
:func:`~ese_toolkit.gates.sides.analysed_apart` adds when the two analyses
were made hours apart).

References
----------
.. [1] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12
   (bootstrap-t). Chapman & Hall, 1993.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .ratio import N_BOOT, RatioTest, mse_ratio_test, ratio_verdict

__all__ = ["CV_WARN", "SPP_RTOL", "TIMING_LABEL", "RatioGate", "TimeRatio", "comparison_mode", "ratio_gate", "known_spp", "known_times", "time_ratio", "timing_warnings"]

#: Above this coefficient of variation of a side's render times, the gate warns.
CV_WARN = 0.25
#: Two sides' mean spp within this relative tolerance count as the same spp.
SPP_RTOL = 0.01
#: How the time ratio is named wherever it is written.
TIMING_LABEL = "timing measured in two runs"


@dataclass(frozen=True)
class TimeRatio:
    """Mean render time, candidate / baseline, with its interval (:func:`time_ratio`).

    ``ratio``, ``low``, ``high``: the ratio of mean times and its
    ``confidence`` interval; ``p_slower``, ``p_faster``: one-sided p-values
    of "candidate slower" / "faster"; ``baseline_s``, ``candidate_s``: the
    mean times; ``baseline_cv``, ``candidate_cv``: each side's coefficient
    of variation (sample SD / mean); ``label``: :data:`TIMING_LABEL`.
    """

    ratio: float
    low: float
    high: float
    confidence: float
    p_slower: float
    p_faster: float
    baseline_s: float
    candidate_s: float
    baseline_cv: float
    candidate_cv: float
    method: str
    label: str = TIMING_LABEL

    def to_dict(self) -> dict[str, object]:
        keys = ("label", "ratio", "low", "high", "confidence", "p_slower", "p_faster", "baseline_s", "candidate_s", "baseline_cv", "candidate_cv", "method")
        return {k: getattr(self, k) for k in keys}

    def describe(self) -> str:
        """One line: ``time ratio candidate/baseline = ... (timing measured in two runs)``."""
        return (
            f"time ratio candidate/baseline = {self.ratio:.4g}, {self.confidence:.0%} interval [{self.low:.4g}, {self.high:.4g}] "
            f"({self.label}; mean times {self.baseline_s:.4g} s vs {self.candidate_s:.4g} s)"
        )


def known_times(t: np.ndarray | None, n: int) -> bool:
    """Every one of ``n`` renders has a finite, positive time."""
    if t is None:
        return False
    t = np.asarray(t, dtype=np.float64).ravel()
    return t.size == n and n > 0 and bool(np.all(np.isfinite(t)) and np.all(t > 0))


def known_spp(spp: np.ndarray | None) -> float | None:
    """The mean spp when every render's spp is known, else ``None``."""
    if spp is None:
        return None
    s = np.asarray(spp, dtype=np.float64).ravel()
    if s.size == 0 or not (np.all(np.isfinite(s)) and np.all(s > 0)):
        return None
    return float(s.mean())


def _same(sb: float | None, sc: float | None) -> bool:
    return sb is not None and sc is not None and abs(sb - sc) <= SPP_RTOL * max(sb, sc)


def _spp_text(spp_b: float | None, spp_c: float | None) -> str:
    return f"{'?' if spp_b is None else f'{spp_b:g}'} vs {'?' if spp_c is None else f'{spp_c:g}'} spp"


def comparison_mode(
    baseline_time: np.ndarray | None,
    candidate_time: np.ndarray | None,
    *,
    baseline_spp: np.ndarray | None = None,
    candidate_spp: np.ndarray | None = None,
    n_baseline: int,
    n_candidate: int,
    equal_time: bool | None = None,
) -> tuple[bool, str]:
    """``(equal_time, why)``: which metric the gate compares, and why (see the module docstring).

    Raises
    ------
    InputError
        ``equal_time=True`` and a side lacks a render's time.

    Examples
    --------
    >>> t = np.full(4, 0.2)
    >>> comparison_mode(t, 2 * t, baseline_spp=np.full(4, 4), candidate_spp=np.full(4, 4), n_baseline=4, n_candidate=4)[0]
    False
    >>> comparison_mode(t, 4 * t, baseline_spp=np.full(4, 4), candidate_spp=np.full(4, 16), n_baseline=4, n_candidate=4)[0]
    True
    """
    has_b, has_c = known_times(baseline_time, n_baseline), known_times(candidate_time, n_candidate)
    sb, sc = known_spp(baseline_spp), known_spp(candidate_spp)
    same = _same(sb, sc)
    missing = " and ".join(nm for nm, k in (("baseline", has_b), ("candidate", has_c)) if not k)
    spp = _spp_text(sb, sc)
    if equal_time:
        if missing:
            raise InputError(f"equal time needs every render's time; unknown for the {missing}")
        tail = f"; both sides at {sb:g} spp, so the verdict rests on the timing of two runs" if same else f" ({spp})"
        return True, "equal-time comparison (asked for): metric E[MSE] x mean time" + tail
    if equal_time is not None:
        tail = "" if same or sb is None or sc is None else f"; the sides' spp differ ({spp}): the ratio compares different sample budgets"
        return False, "equal-sample comparison (asked for): metric E[MSE]" + tail
    if missing:
        return False, f"equal-sample comparison (automatic): render times unknown for the {missing} (equal time needs both)"
    if same:
        return False, f"equal-sample comparison (automatic): both sides at {sb:g} spp; metric E[MSE], the time ratio reported on its own"
    why = f"the sides' spp differ ({spp})" if sb is not None and sc is not None else f"spp unknown ({spp})"
    return True, f"equal-time comparison (automatic: {why} and both sides know every render's time): metric E[MSE] x mean time"


def _cv(t: np.ndarray) -> float:
    return float(t.std(ddof=1) / t.mean()) if t.size > 1 and t.mean() > 0 else math.nan


def time_ratio(baseline_time: np.ndarray, candidate_time: np.ndarray, *, confidence: float = 0.95, seed: int = 0, n_boot: int = 4000) -> TimeRatio:
    """The ratio of mean render times, candidate / baseline, with a studentized bootstrap interval.

    The interval and p-values are those of
    :func:`~ese_toolkit.gates.ratio.mse_ratio_test` applied to the times
    (bootstrap-t of the log ratio, each side resampled on its own; p the
    larger of the bootstrap-t's and the studentized permutation test's).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = time_ratio(rng.gamma(25, 0.2 / 25, 40), rng.gamma(25, 0.4 / 25, 40), n_boot=500)
    >>> 1.8 < r.ratio < 2.2 and r.low > 1
    True
    """
    tb = np.asarray(baseline_time, dtype=np.float64).ravel()
    tc = np.asarray(candidate_time, dtype=np.float64).ravel()
    if not (known_times(tb, tb.size) and known_times(tc, tc.size)):
        raise InputError("render times must be finite and positive, one per render")
    rt = mse_ratio_test(tb, tc, confidence=confidence, seed=seed, n_boot=n_boot)
    method = rt.method.replace("the log ratio", "the log ratio of mean times", 1)
    return TimeRatio(rt.ratio, rt.low, rt.high, confidence, rt.p_worse, rt.p_better, float(tb.mean()), float(tc.mean()), _cv(tb), _cv(tc), method)


def timing_warnings(timing: TimeRatio | None, *, equal_time: bool, same_spp: bool) -> list[str]:
    """The warnings about the render times (see the module docstring); ``[]`` when there is nothing to say.

    Examples
    --------
    >>> t = TimeRatio(1.4, 1.2, 1.7, 0.95, 0.001, 1.0, 0.17, 0.25, 0.4, 0.4, "m")
    >>> len(timing_warnings(t, equal_time=False, same_spp=True))
    3
    """
    if timing is None:
        return []
    out = []
    for role, cv in (("baseline", timing.baseline_cv), ("candidate", timing.candidate_cv)):
        if cv > CV_WARN:
            out.append(f"the {role}'s render times spread widely (coefficient of variation {cv:.2f} > {CV_WARN:g}): load or scheduling, "
                       "not only the renderer, sets them")
    if same_spp and not timing.low <= 1 <= timing.high:
        out.append(f"at the same spp the mean render time differs (time ratio {timing.ratio:.3g} [{timing.low:.3g}, {timing.high:.3g}]): "
                   "a slower or faster renderer, or two runs at different speeds (other machine, load or build); only one job's timing tells them apart")
    if equal_time:
        out.append("the two sides' times come from two runs (no host or date is recorded with them): times from different runs or machines "
                   "are not comparable unless both sets were rendered in one job on one machine")
    return out


@dataclass(frozen=True)
class RatioGate:
    """The ratio stage of the regression gate (:func:`ratio_gate`).

    ``test``: the :class:`~ese_toolkit.gates.ratio.RatioTest` of the chosen
    metric; ``verdict``, ``why``: :func:`~ese_toolkit.gates.ratio.ratio_verdict`
    at ``alpha``; ``equal_time``, ``mode``: :func:`comparison_mode`;
    ``timing``: :func:`time_ratio` when both sides have times, else ``None``;
    ``same_spp``: both sides' spp known and equal; ``warnings``:
    :func:`timing_warnings`.
    """

    test: RatioTest
    verdict: str
    why: str
    equal_time: bool
    mode: str
    timing: TimeRatio | None
    same_spp: bool
    warnings: tuple[str, ...]


def ratio_gate(
    baseline_mse: np.ndarray,
    candidate_mse: np.ndarray,
    *,
    baseline_time: np.ndarray | None = None,
    candidate_time: np.ndarray | None = None,
    baseline_spp: np.ndarray | None = None,
    candidate_spp: np.ndarray | None = None,
    equal_time: bool | None = None,
    alpha: float = 0.01,
    confidence: float = 0.95,
    seed: int = 0,
    n_boot: int = N_BOOT,
) -> RatioGate:
    """The mode, the ratio test of its metric, its verdict, the time ratio and the warnings, from per-render values.

    What :func:`~ese_toolkit.gates.compare` decides on, from raw per-render
    MSE, times (``None`` or NaN where unknown) and spp. In equal-time mode
    the metric of a side is ``mean(MSE) x mean(time)`` and the test
    resamples the renders' ``(MSE, time)`` pairs together (see
    :func:`~ese_toolkit.gates.ratio.mse_ratio_test`), so its interval holds
    the times' own noise and their correlation with the MSE.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> m = lambda: rng.gamma(50, 0.02, 40)
    >>> g = ratio_gate(m(), m(), baseline_time=rng.gamma(6, 0.17 / 6, 40), candidate_time=rng.gamma(6, 0.25 / 6, 40),
    ...                baseline_spp=np.full(40, 4), candidate_spp=np.full(40, 4), n_boot=500)
    >>> g.equal_time, g.verdict, g.timing.ratio > 1.2
    (False, 'pass', True)
    """
    mb = np.asarray(baseline_mse, dtype=np.float64).ravel()
    mc = np.asarray(candidate_mse, dtype=np.float64).ravel()
    tb = None if baseline_time is None else np.asarray(baseline_time, dtype=np.float64).ravel()
    tc = None if candidate_time is None else np.asarray(candidate_time, dtype=np.float64).ravel()
    et, mode = comparison_mode(tb, tc, baseline_spp=baseline_spp, candidate_spp=candidate_spp, n_baseline=mb.size, n_candidate=mc.size,
                               equal_time=equal_time)
    rt = mse_ratio_test(mb, mc, baseline_time=tb if et else None, candidate_time=tc if et else None, confidence=confidence, seed=seed, n_boot=n_boot)
    verdict, why = ratio_verdict(rt, alpha)
    timing = None
    if known_times(tb, mb.size) and known_times(tc, mc.size):
        timing = time_ratio(tb, tc, confidence=confidence, seed=seed + 2, n_boot=n_boot)
    same = _same(known_spp(baseline_spp), known_spp(candidate_spp))
    return RatioGate(rt, verdict, why, et, mode, timing, same, tuple(timing_warnings(timing, equal_time=et, same_spp=same)))
