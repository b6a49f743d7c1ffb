"""The regression gate, :func:`compare`: is the candidate renderer worse than the baseline?

The method
----------
- The mode (:func:`~ese_toolkit.gates.timing.comparison_mode`): **equal
  samples**, metric ``E = mean_n MSE_n`` (raw MSE), when both sides' spp
  are known and equal, or when a side lacks a render's time; **equal
  time**, metric ``E = mean_n MSE_n x mean_n t_n`` (the inverse
  efficiency, so a renderer twice as noisy but four times as fast passes),
  when the spp differ or are unknown and both sides know every render's
  time, or when ``equal_time=True``. The messages and the JSON say which
  and why (``mode``, ``mode_reason``).
- The time ratio (mean time, candidate / baseline) is reported on its own
  whenever both sides have times, with its own interval, as "timing
  measured in two runs" (:func:`~ese_toolkit.gates.timing.time_ratio`);
  warnings when the times spread widely, differ at the same spp, or come
  from two runs and decide the verdict
  (:func:`~ese_toolkit.gates.timing.timing_warnings`).
- :func:`~ese_toolkit.gates.ratio.mse_ratio_test` gives ``E_c / E_b``
  with a ``confidence`` interval and one-sided p-values (bootstrap-t of
  the log ratio, each set resampled on its own, valid when the two MSE
  distributions differ in shape). In equal-time mode each render's
  ``(MSE, time)`` pair is resampled (and permuted) as one, so the interval
  and the test carry the times' own noise [2]_.
- Verdict (:func:`~ese_toolkit.gates.ratio.ratio_verdict`) at
  ``alpha_ratio``: ``"regression"``, ``"improvement"``, ``"pass"``, or
  ``"inconclusive"`` when a side's MSE values are too skewed for its
  number of renders to trust that verdict, with how many renders would
  settle it.
- The two sides must have been analysed against the same reference, by the
  decoded reference's pixel digest
  (:func:`~ese_toolkit.gates.sides.check_references`), unless
  ``allow_different_references``.
- The ESE bands [1]_ compared band by band in three frequency ranges
  (:data:`FREQUENCY_RANGES`); descriptive, they say where a change is.
- With a reference (given, found beside the candidate's renders, or
  named by its saved analysis) the candidate's renders are checked for
  bias with :func:`~ese_toolkit.gates.check.check` at ``alpha_bias``. A saved or in-memory
  candidate's renders are re-read from the folder its analysis names
  (``options["renders_dir"]``); when they are gone the check is skipped
  and the messages say why.
- Levels: with the bias check, ``alpha_ratio = alpha_bias = alpha / 2``
  (the whole gate's false alarms at most ``alpha``); without it
  ``alpha_ratio = alpha``.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
.. [2] A. C. Davison, D. V. Hinkley. Bootstrap Methods and their
   Application, ch. 2-3 (the ratio of two means of paired data, resampled
   as pairs; studentized intervals). Cambridge University Press, 1997.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..spec import ReadSpec, read_options
from .. import __version__
from .._json import jsonable
from .._validate import check_choice, check_probability
from ..color import COLOR_MODES
from ..errors import EseError, InputError
from ..parallel import import_in_background
from ..result import INCONCLUSIVE_POLICIES, Result
from .bands import FREQUENCY_RANGES, bands_table
from .candidate import CandidateBias
from .check import check
from .plots import plot_compare
from .ratio import N_BOOT, SideTail
from .result import CheckResult, input_label, save_failure
from .sides import analysed_apart, as_analysis, check_pair, check_references, dependence, input_record, is_saved_analysis
from .timing import RatioGate, TimeRatio, ratio_gate

__all__ = ["FREQUENCY_RANGES", "INCONCLUSIVE_POLICIES", "CompareResult", "compare"]



@dataclass(frozen=True, eq=False)
class CompareResult(Result):
    """The regression gate's verdict (:func:`compare`).

    ``ratio``, ``low``, ``high``: ``E_candidate / E_baseline`` with its
    ``confidence`` interval (``E`` = expected MSE, or expected MSE x mean
    render time when ``equal_time``); ``p_value``: one-sided p of "candidate
    worse"; ``verdict``: ``"regression"`` (``p_value < alpha_ratio``),
    ``"improvement"`` (``p_better < alpha_ratio``), ``"pass"``, or
    ``"inconclusive"`` when a side's per-render values are too skewed for
    its N to trust that verdict (the reason and the renders needed are in
    ``messages``); ``baseline_tail``, ``candidate_tail``: the diagnostics
    (:class:`~ese_toolkit.gates.ratio.SideTail`); ``bands``: the
    band-by-band table; ``bias``: the candidate's :class:`CheckResult` or
    ``None``; ``alpha_ratio``, ``alpha_bias``: the levels of the two parts
    (``alpha / 2`` each when the bias check runs); ``failed``: what the exit
    code acts on (regression, biased candidate, or inconclusive unless
    ``inconclusive == "pass"``); ``mode_reason``: why equal samples or equal
    time (:func:`~ese_toolkit.gates.timing.comparison_mode`); ``timing``:
    the time ratio, "timing measured in two runs"
    (:class:`~ese_toolkit.gates.timing.TimeRatio`, ``None`` without times);
    ``warnings``: what makes the verdict less trustworthy than its p-value
    (timing, unverified or different references); ``inputs``, ``reference``:
    the two sides and the reference (path, pixel digest, how it was
    verified); ``toolkit_version``; ``analyses``: the baseline's and the
    candidate's :class:`~ese_toolkit.analysis.Analysis` (for the report).
    """

    ratio: float
    low: float
    high: float
    p_value: float
    verdict: str
    bands: Any
    bias: CheckResult | None
    messages: tuple[str, ...]
    p_better: float
    alpha: float
    confidence: float
    equal_time: bool
    method: str
    baseline: float
    candidate: float
    n_baseline: int
    n_candidate: int
    metric: str
    baseline_mse: np.ndarray | None = None
    candidate_mse: np.ndarray | None = None
    alpha_ratio: float | None = None
    alpha_bias: float | None = None
    inconclusive: str = "fail"
    baseline_tail: SideTail | None = None
    candidate_tail: SideTail | None = None
    mode_reason: str = ""
    timing: TimeRatio | None = None
    warnings: tuple[str, ...] = ()
    inputs: dict[str, Any] | None = None
    reference: dict[str, Any] | None = None
    toolkit_version: str = __version__
    analyses: tuple[Any, Any] | None = None

    @property
    def biased(self) -> bool:
        """The bias check ran and called the candidate biased."""
        return self.bias is not None and _bias_verdict(self.bias) == "biased"

    @property
    def is_inconclusive(self) -> bool:
        """The ratio verdict, or the bias check, is inconclusive."""
        return self.verdict == "inconclusive" or (self.bias is not None and _bias_verdict(self.bias) == "inconclusive")

    @property
    def failed(self) -> bool:
        """True for a regression, a biased candidate, or (by policy) an inconclusive gate."""
        if self.verdict == "regression" or self.biased:
            return True
        return self.is_inconclusive and self.inconclusive == "fail"

    def _gate_state(self) -> tuple[bool, bool]:
        """:meth:`~ese_toolkit.result.Result.exit_code`: 1 regression or biased candidate, 3 inconclusive (policy ``"fail"``), else 0."""
        return self.verdict == "regression" or self.biased, self.is_inconclusive

    def _inconclusive_policy(self) -> str:
        return self.inconclusive

    def worse_bands(self) -> list[str]:
        """``"band/range"`` labels whose interval lies wholly above 1."""
        b = self.bands
        return [f"{r.band}/{r.range}" for r in b.itertuples() if r.worse]

    def better_bands(self) -> list[str]:
        b = self.bands
        return [f"{r.band}/{r.range}" for r in b.itertuples() if r.better]

    def to_dict(self) -> dict[str, Any]:
        """The JSON verdict."""
        side = lambda v, n, t: {"value": v, "n": n, **({} if t is None else {"tail": t.to_dict()})}  # noqa: E731
        return jsonable(
            {
                "verdict": self.verdict,
                "gate": "fail" if self.failed else "pass",
                "biased": self.biased,
                "inconclusive": self.inconclusive,
                "metric": self.metric,
                "equal_time": self.equal_time,
                "mode": "equal time" if self.equal_time else "equal samples",
                "mode_reason": self.mode_reason,
                "ratio": self.ratio,
                "low": self.low,
                "high": self.high,
                "confidence": self.confidence,
                "p_value": self.p_value,
                "p_better": self.p_better,
                "alpha": self.alpha,
                "alpha_ratio": self.alpha_ratio,
                "alpha_bias": self.alpha_bias,
                "test": "one-sided: candidate worse (ratio > 1); " + self.method,
                "baseline": side(self.baseline, self.n_baseline, self.baseline_tail),
                "candidate": side(self.candidate, self.n_candidate, self.candidate_tail),
                "worse_bands": self.worse_bands(),
                "better_bands": self.better_bands(),
                "bands": self.bands.to_dict(orient="records"),
                "timing": None if self.timing is None else self.timing.to_dict(),
                "bias": None if self.bias is None else self.bias.to_dict(),
                "warnings": list(self.warnings),
                "messages": list(self.messages),
                "inputs": self.inputs,
                "reference": self.reference,
                "toolkit_version": self.toolkit_version,
            }
        )

    def save(self, out_dir: str | PathLike, *, prefix: str = "") -> dict[str, Path]:
        """Write ``{prefix}compare.json``, ``{prefix}bands.csv`` and ``{prefix}compare.png``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"verdict": out / f"{prefix}compare.json", "bands": out / f"{prefix}bands.csv", "plot": out / f"{prefix}compare.png"}
        self.write_json(paths["verdict"])
        self.bands.to_csv(paths["bands"], index=False)
        plot_compare(self, paths["plot"])
        if self.bias is not None and _bias_verdict(self.bias) != "unbiased":
            paths.update({f"bias_{k}": v for k, v in self.bias.save(out, prefix=f"{prefix}bias_").items()})
        return paths


def _bias_verdict(bias: CheckResult) -> str:
    v = getattr(bias, "verdict", None)
    return v if isinstance(v, str) else ("unbiased" if bias.passed else "biased")


def _saved_renders(an) -> tuple[Any, str]:
    """The renders an Analysis was made from, re-found on disk from its options, or ``(None, why)``."""
    folder = an.options.get("renders_dir")
    if not folder:
        return None, "the candidate's analysis does not name a renders folder (made from arrays or a list of paths)"
    paths = [Path(folder) / f for f in an.files]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        return None, f"{len(missing)} of the candidate's {len(paths)} renders are no longer in {folder} (e.g. {missing[0].name})"
    return paths, ""


def _bias_source(candidate: Any, an_c, cand_renders: bool, reference: Any, messages: list[str]) -> tuple[Any, Any] | None:
    """(renders, reference) for the bias check, or None with the reason in ``messages``."""
    from ..io.discovery import discover_renders, is_pathlike

    ref = reference
    if ref is None and cand_renders and is_pathlike(candidate):
        try:
            ref = discover_renders(candidate).reference
        except EseError:
            ref = None
    if ref is None:
        label = an_c.options.get("reference")
        if label and label not in ("mean of the renders", "array") and Path(str(label)).is_file():
            ref = label
    if ref is None:
        messages.append("no reference known: the candidate was not checked for bias")
        return None
    if cand_renders:
        return candidate, ref
    src, why = _saved_renders(an_c)
    if src is None:
        messages.append(f"the candidate was not checked for bias: {why}")
        return None
    messages.append(f"bias check on the candidate's renders re-read from {an_c.options.get('renders_dir')}")
    return src, ref


def _bias_result(early: Any, source: tuple[Any, Any], check_opts: dict[str, Any], messages: list[str]) -> CheckResult:
    """The bias check of ``source``, said in ``messages``: from the moments that rode on the candidate's analysis when it is
    the check planned before it (:class:`~.candidate.CandidateBias`), else a pass of its own (a saved candidate's renders)."""
    if early is not None and early.checks(*source):
        bias = early.result()
    else:
        bias = check(source[0], source[1], **check_opts)
    bv = _bias_verdict(bias)
    word = {"unbiased": "candidate unbiased", "biased": "candidate BIASED"}.get(bv, f"candidate bias check {bv.upper()}")
    a = check_opts["alpha"]
    messages.append(f"{word} against the reference (bias check at alpha/2 = {a:g}: p = {bias.p_value:.3g}; {_failing_text(bias)})")
    return bias


def _failing_text(bias: CheckResult) -> str:
    """Which elements failed, per tile level (``16x16 tiles: 1 of 4 fail``), or ``none fail``."""
    parts = [f"{lv.name}: {lv.failing} of {lv.n_elements} fail" for lv in bias.levels if lv.failing]
    if "whole image" in bias.rejected_by:
        parts.append("the whole-image mean rejected")
    if not parts and bias.failing:
        parts.append(f"{bias.failing} element{'s' if bias.failing != 1 else ''} fail{'' if bias.failing != 1 else 's'}")
    return ", ".join(parts) or "none fail"


def _checked(alpha, confidence, color, inconclusive, equal_time, seed, allow) -> tuple[float, float]:
    """Validated ``(alpha, confidence)``; the other options checked."""
    alpha = check_probability("alpha", alpha)
    confidence = check_probability("confidence", confidence)
    check_choice("color", color, COLOR_MODES)
    check_choice("inconclusive", inconclusive, INCONCLUSIVE_POLICIES)
    if equal_time is not None and not isinstance(equal_time, (bool, np.bool_)):
        raise InputError(f"equal_time must be True, False or None; got {equal_time!r}")
    if not isinstance(allow, (bool, np.bool_)):
        raise InputError(f"allow_different_references must be True or False; got {allow!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an integer; got {seed!r}")
    return alpha, confidence


def compare(
    baseline: Any,
    candidate: Any,
    *,
    reference: Any = None,
    alpha: float = 0.01,
    equal_time: bool | None = None,
    confidence: float = 0.95,
    seed: int = 0,
    color: str = "luminance",
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    reference_layer: str | None = None,
    reference_channels: Sequence[str] | None = None,
    workers: int | None = None,
    n_boot: int = N_BOOT,
    inconclusive: str = "fail",
    allow_different_references: bool = False,
    save_dir: str | PathLike | None = None,
    input_transfer: str | None = None,
    crop: Sequence[int] | None = None, read: ReadSpec | None = None,
) -> CompareResult:
    """Is the candidate renderer worse than the baseline? (the regression gate; the method is in the module's docstring).

    Parameters
    ----------
    baseline, candidate
        Render folders (or anything :func:`ese_toolkit.analysis.analyze` reads), folders saved by ``ese analyze --out``
        (so a baseline is analysed once and reused), or :class:`~ese_toolkit.analysis.Analysis` objects.
    reference
        Reference for render folders and the bias check. Default: a render folder's own ``reference.exr``, else the
        mean of its renders (MSE is then variance only; the messages say so).
    alpha
        False-alarm level of the whole gate for an unchanged, unbiased renderer.
    equal_time
        ``True``: compare ``E[MSE] x mean time``; ``False``: ``E[MSE]``; ``None``: equal samples when both sides'
        spp are known and equal or a side lacks times, else equal time.
    confidence, seed, n_boot
        Coverage of the intervals; seed and replicates of the resampling.
    color, layer, channels, reference_layer, reference_channels, workers, input_transfer, crop, read
        To :func:`~ese_toolkit.analysis.analyze` for render folders (``read``: a :class:`~ese_toolkit.spec.ReadSpec`) and the bias
        check, which rides on the candidate's analysis (one decode; a saved analysis must be of the same ``crop``).
    inconclusive
        ``"fail"`` (default) or ``"pass"``: what an inconclusive gate does.
    allow_different_references, save_dir
        Compare sides analysed against different references (by pixel digest) instead of refusing them. When the
        gate fails, write the JSON verdict, the band table and a plot in ``save_dir``.

    Returns
    -------
    CompareResult

    Examples
    --------
    >>> from ese_toolkit.analysis import analyze
    >>> rng = np.random.default_rng(0)
    >>> ref = np.ones((16, 16))
    >>> base = analyze(ref + rng.normal(0, 0.1, (30, 16, 16)), ref, workers=1, examples=False)
    >>> cand = analyze(ref + rng.normal(0, 0.2, (30, 16, 16)), ref, workers=1, examples=False)
    >>> r = compare(base, cand, n_boot=1000)
    >>> r.verdict, round(r.ratio, 1), r.failed, r.equal_time
    ('regression', 4.0, True, False)
    """
    alpha, confidence = _checked(alpha, confidence, color, inconclusive, equal_time, seed, allow_different_references)
    messages: list[str] = []
    opts = read_options(read, color=color, layer=layer, channels=channels, reference_layer=reference_layer,
                        reference_channels=reference_channels, input_transfer=input_transfer, crop=crop)  # what both sides' analyses read
    check_opts = {"alpha": alpha / 2, **opts}  # the bias check's options
    early = CandidateBias.plan(candidate, reference, check_opts)  # the candidate's bias check rides on its analysis: one decode
    import_in_background("pandas", "scipy.special")  # the band table's and the bias test's, while the sides are analysed
    an_b, an_c, cand_renders, scales, ref_record, ref_warnings = _sides(baseline, candidate, reference, {**opts, "workers": workers,
                                                                        "messages": messages}, allow_different_references, early=early)
    source = _bias_source(candidate, an_c, cand_renders, reference, messages)
    bias_run = (early, source, check_opts) if source is not None else None
    result = _decide(an_b, an_c, scales, bias_run, messages, ref_warnings, equal_time=equal_time, alpha=alpha,
                     confidence=confidence, seed=seed, n_boot=n_boot, inconclusive=inconclusive,
                     inputs={"baseline": input_record(baseline, an_b), "candidate": input_record(candidate, an_c)}, reference=ref_record)
    if save_dir is not None and result.failed:
        save_failure(result, save_dir, f"compare-{input_label(candidate) if not hasattr(candidate, 'name') else input_label(candidate.name)}")
    return result


def _sides(baseline: Any, candidate: Any, reference: Any, opts: dict[str, Any], allow_different: bool, *, early: Any = None) -> tuple:
    """Both sides as analyses, checked as a pair: ``(an_b, an_c, candidate renders at hand, radial scales, reference record, warnings)``.

    ``early``: the candidate's planned bias check (:class:`~.candidate.CandidateBias`), whose rider the candidate's analysis feeds.
    """
    an_b, _, scale_b = as_analysis(baseline, reference, role="baseline", **opts)
    an_c, cand_renders, scale_c = as_analysis(candidate, reference, role="candidate", riders=early.riders() if early else None, **opts)
    check_pair(an_b, an_c, opts["messages"])
    ref_warnings: list[str] = []
    ref_record = check_references(an_b, an_c, allow_different=allow_different, messages=ref_warnings)
    return an_b, an_c, cand_renders, (scale_b, scale_c), ref_record, tuple(ref_warnings)


def _decide(an_b, an_c, scales: tuple[float, float], bias_run: tuple | None, messages: list[str], ref_warnings: tuple[str, ...], *,
            equal_time: bool | None, alpha: float, confidence: float, seed: int, n_boot: int, inconclusive: str,
            inputs: dict[str, Any], reference: dict[str, Any]) -> CompareResult:
    """The ratio stage, the bands, the messages and the bias check (``bias_run``: ``(early, source, check options)`` or ``None``) as a result."""
    a_ratio = alpha / 2 if bias_run is not None else alpha
    mb, mc = np.asarray(an_b.mse), np.asarray(an_c.mse)  # raw MSE always; scales are the time scales of the radial spectra (bands)
    gate = _ratio_stage(an_b, an_c, mb, mc, equal_time, a_ratio, confidence=confidence, seed=seed, n_boot=n_boot)
    apart = analysed_apart(an_b, an_c) if gate.equal_time else ""
    rt, warns = gate.test, gate.warnings + ((apart,) if apart else ()) + ref_warnings
    mul_b, mul_c = (float(np.mean(an_b.time_s)), float(np.mean(an_c.time_s))) if gate.equal_time else (1.0, 1.0)
    bands = bands_table(an_b, an_c, scales[0], scales[1], mul_b, mul_c, confidence=confidence, seed=seed, n_boot=n_boot)
    metric = "E[MSE] x mean time" if gate.equal_time else "E[MSE]"
    _summary_messages(messages, gate, warns, bands, metric=metric, confidence=confidence, a_ratio=a_ratio)
    bias = None if bias_run is None else _bias_result(*bias_run, messages)
    return CompareResult(
        ratio=rt.ratio, low=rt.low, high=rt.high, p_value=rt.p_worse, verdict=gate.verdict, bands=bands, bias=bias,
        messages=tuple(messages), p_better=rt.p_better, alpha=alpha, confidence=confidence, equal_time=gate.equal_time,
        method=rt.method, baseline=rt.baseline, candidate=rt.candidate, n_baseline=rt.n_baseline, n_candidate=rt.n_candidate,
        metric=metric, baseline_mse=mb * mul_b, candidate_mse=mc * mul_c, alpha_ratio=a_ratio,
        alpha_bias=alpha / 2 if bias is not None else None, inconclusive=inconclusive,
        baseline_tail=rt.baseline_tail, candidate_tail=rt.candidate_tail, mode_reason=gate.mode, timing=gate.timing, warnings=warns,
        inputs=inputs, reference=reference, analyses=(an_b, an_c),
    )


def _ratio_stage(an_b, an_c, mb, mc, equal_time: bool | None, a_ratio: float, *, confidence: float, seed: int, n_boot: int) -> RatioGate:
    """The mode, the ratio test and its verdict (:func:`~ese_toolkit.gates.timing.ratio_gate`); renders that are not independent make it inconclusive."""
    gate = ratio_gate(mb, mc, baseline_time=an_b.time_s, candidate_time=an_c.time_s, baseline_spp=an_b.spp, candidate_spp=an_c.spp,
                      equal_time=equal_time, alpha=a_ratio, confidence=confidence, seed=seed, n_boot=n_boot)
    dependent = dependence(an_b, an_c)
    return replace(gate, verdict="inconclusive", why=dependent) if dependent else gate


def _summary_messages(messages: list[str], gate: RatioGate, warns: tuple[str, ...], bands, *, metric: str, confidence: float, a_ratio: float) -> None:
    """The verdict line first, then the mode, the time ratio, the warnings; the bands and the tails after the others."""
    rt, why = gate.test, gate.why
    head = [
        f"{gate.verdict}: {metric} ratio candidate/baseline = {rt.ratio:.4g}, {confidence:.0%} interval [{rt.low:.4g}, {rt.high:.4g}], "
        f"one-sided p(worse) = {rt.p_worse:.3g} at alpha = {a_ratio:g}" + (f"; {why}" if why else ""),
        gate.mode,
    ]
    if gate.timing is not None:
        head.append(gate.timing.describe() + ("" if gate.equal_time else ", not part of the verdict"))
    messages[:0] = head + [f"warning: {w}" for w in warns]
    worse = [f"{r.band}/{r.range}" for r in bands.itertuples() if r.worse and r.band != "mean"]
    if worse:
        messages.append("worse in (percentile band/frequency range): " + ", ".join(worse))
    for nm, t in (("baseline", rt.baseline_tail), ("candidate", rt.candidate_tail)):
        if t is not None and t.heavy_tail_observed:
            messages.append(f"heavy tail observed in the {nm}: one render holds {t.max_share:.0%} of its total MSE, so its mean rests on that render")
        if t is not None and t.n < 20:
            messages.append(f"the {nm} has only {t.n} renders: the bootstrap interval is rough below ~20")
