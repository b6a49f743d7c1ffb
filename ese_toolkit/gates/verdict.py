"""The verdict stage of :func:`~ese_toolkit.gates.check`: the families' results into one story.

One story per verdict: the head line names the family that rejected (a tile
level, or the whole image) and the saved map is that level's; when only the
whole image rejects, the map is the coarsest level with t-tested elements
(its signed t still shows where the mean is off). Every verdict states its
coverage (the share of pixels tested at each level) and the one rule that
turns untested area into "inconclusive" (:data:`UNCOVERED_SHARE`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .image import ImageTest
from .result import CheckResult, LevelResult, format_p
from .screen import SKEW_RHO

__all__ = ["IMAGE_SHARE", "UNCOVERED_SHARE", "METHOD", "COVERAGE_RULE", "VerdictContext", "build_result"]

#: Share of alpha given to the whole-image test (the tile levels share the rest).
IMAGE_SHARE = 0.5
#: Largest share of pixels no level may test before the verdict is inconclusive.
UNCOVERED_SHARE = 0.5
#: The procedure, as named in the results.
METHOD = (
    "multi-scale tile t-tests (levels at Bonferroni shares of alpha) screened by pooled skewness "
    "(Edgeworth tail error <= {rho} at each level's z), constant tiles judged by the non-negativity bound, "
    "whole-image t-test of the per-render means screened the same way; differences within the reference's "
    "precision shrunk to 0"
)
#: The coverage rule, the same for every set.
COVERAGE_RULE = (
    f"a set with no rejection is inconclusive when more than {UNCOVERED_SHARE:.0%} of its pixels are untested at every level "
    "(too skewed for the renders at hand, or constant and undecided by the bound)"
)


@dataclass(frozen=True)
class VerdictContext:
    """What the verdict reports beside the tests: options, reference precision, inputs, messages so far."""

    alpha: float
    correction: str
    test: str
    screen: str | None  # the screen's rule (a key of SKEW_RULES), None when off
    reasons: tuple[str, ...] = ()
    blocking: bool = False
    identical: bool = False
    precision: float = 0.0
    precision_note: str = ""
    reference_spp: float | None = None
    inputs: Mapping[str, Any] = field(default_factory=dict)
    reference_digest: str | None = None
    messages: tuple[str, ...] = ()
    skipped: tuple[tuple[str, str], ...] = ()


def _reasons(n: int, results: Sequence[LevelResult], covered: np.ndarray, img: ImageTest | None, extra) -> tuple[list[str], int | None]:
    """Why the data cannot support a calibrated verdict, and how many renders would settle it."""
    reasons, needs = [str(x) for x in extra], []  # the one place outside reasons (e.g. independence) enter
    if img is not None and not img.testable:
        reasons.append(
            f"the whole-image mean is too skewed for a calibrated test at N = {n} (pooled skewness {img.skewness:.3g}); "
            f"about {img.renders_needed} renders (or {img.renders_needed / n:.2g}x the samples per render) would settle it"
        )
        needs.append(img.renders_needed)
    unc, size = int((~covered).sum()), covered.size
    if unc > UNCOVERED_SHARE * size:
        cand = [lv for lv in results if lv.renders_needed]
        best = min(cand, key=lambda lv: lv.renders_needed) if cand else None
        hint = (
            f"; about {best.renders_needed} renders (or {best.renders_needed / n:.2g}x the samples per render) would make the {best.name} testable"
            if best else ""
        )
        reasons.append(f"{unc} of {size} pixels ({unc / size:.1%}) are untested at every level, more than {UNCOVERED_SHARE:.0%}{hint}")
        if best:
            needs.append(best.renders_needed)
    return reasons, (max(needs) if needs else None)


def _reported(results: Sequence[LevelResult], rejecting: Sequence[LevelResult], image_only: bool) -> LevelResult:
    """The level whose maps are saved: the most significant rejecting one; the coarsest t-tested one when only
    the whole image rejects; else the finest tested."""
    if rejecting:
        return min(rejecting, key=lambda lv: lv.p_value / lv.alpha)
    tested = [lv for lv in results if lv.n_tested]
    if image_only and tested:
        return max(tested, key=lambda lv: lv.tile)
    return tested[0] if tested else results[0]


def _level_line(lv: LevelResult) -> str:
    skew = f"pooled |g| 99th pct {lv.skewness:.3g}, " if np.isfinite(lv.skewness) else ""
    return (
        f"{lv.name}: {lv.n_tested} of {lv.n_elements} t-tested, {lv.n_constant} constant judged by the bound, "
        f"{lv.untestable} too skewed ({skew}z {lv.z:.2f}); "
        f"{lv.failing} fail, smallest corrected p {format_p(lv.p_value)} at alpha {lv.alpha:.3g}; {lv.coverage:.1%} of the pixels tested"
    )


def coverage_of(results: Sequence[LevelResult], covered: np.ndarray) -> dict[str, Any]:
    """Share of pixels tested per level (keys ``"1"``, ``"2"``, ...), at any level, and the rule."""
    out: dict[str, Any] = {str(lv.tile): lv.coverage for lv in results}
    out["any"] = float(covered.mean()) if covered.size else 0.0
    out["rule"] = COVERAGE_RULE
    return out


def _coverage_line(results: Sequence[LevelResult], covered: np.ndarray) -> str:
    per = ", ".join(f"{lv.name} {lv.coverage:.1%}" for lv in results)
    return f"coverage (share of pixels tested): {per}; at some level {covered.mean():.1%}; rule: {COVERAGE_RULE}"


def _head(verdict: str, rejecting, img_rejects: bool, lv: LevelResult, img: ImageTest | None, ctx: VerdictContext, n: int,
          n_levels: int, failing: int) -> str:
    img_part = "" if img is None else (
        f"whole-image mean {img.relative_bias:+.3%} vs reference, p {format_p(img.p_value)}" + ("" if img.testable else " (too skewed to trust)")
    )
    if ctx.blocking:  # the counts mean nothing when the renders are copies of each other
        return f"inconclusive: the renders are not independent, so no test can be trusted (as if independent: {failing} elements fail)" + (f"; {img_part}" if img_part else "")
    if verdict == "biased" and ctx.identical:
        return (
            f"biased: all {n} renders are identical and differ from the reference: {img_part} "
            f"(prediction z-test with the reference's own variance, z = {img.statistic:.3g}); map at pixels"
        )
    if verdict == "biased" and rejecting:
        first = rejecting[0] if len(rejecting) == 1 else min(rejecting, key=lambda x: x.p_value / x.alpha)
        also = [x.name for x in rejecting if x is not first] + (["whole image"] if img_rejects else [])
        return (
            f"biased: rejected by the {first.name} ({first.failing} of {first.n_tested + first.n_constant} fail, "
            f"smallest corrected p {format_p(first.p_value)} at alpha {first.alpha:.3g})"
            + (f"; also rejected by the {', '.join(also)}" if also else "") + (f"; {img_part}" if img_part else "")
        )
    if verdict == "biased":
        where = f"map at {lv.name}" if lv.n_tested else "no tile level is t-testable, the map shows no element"
        return (
            f"biased: the whole-image mean is off ({img.relative_bias:+.3%} vs reference, t = {img.statistic:.3g}, p {format_p(img.p_value)} "
            f"at alpha {ctx.alpha * IMAGE_SHARE:.3g}); no tile level rejects; {where}"
        )
    lead = f"{verdict}: no family rejects ({n_levels} tile level(s), {ctx.correction} within each level, and the whole image)"
    return lead + (f"; {img_part}" if img_part else "")


def build_result(n: int, n_reference: int | None, v1: np.ndarray, results: list[LevelResult], covered: np.ndarray,
                 img: ImageTest | None, ctx: VerdictContext) -> CheckResult:
    """Combine the families into the verdict (``v1``: the renders' per-pixel variance, for the zero-variance count)."""
    alpha = ctx.alpha
    rejecting = [lv for lv in results if lv.p_value < lv.alpha]
    img_ok = img is not None and img.testable
    img_rejects = img_ok and img.p_value < alpha * IMAGE_SHARE
    fams = [(lv.p_value, lv.alpha) for lv in results] + ([(img.p_value, alpha * IMAGE_SHARE)] if img_ok else [])
    biased = bool(rejecting) or img_rejects
    p_global = min(1.0, min(p * alpha / a for p, a in fams)) if fams else 1.0
    why, need = _reasons(n, results, covered, img, ctx.reasons)
    verdict = "inconclusive" if ctx.blocking else "biased" if biased else ("inconclusive" if why else "unbiased")
    lv = _reported(results, rejecting, img_rejects and not rejecting)
    rejected_by = () if verdict != "biased" else tuple(x.name for x in rejecting) + (("whole image",) if img_rejects else ())
    failing = sum(x.failing for x in results)
    n_judged = sum(x.n_tested + x.n_constant for x in results)
    head = _head(verdict, rejecting, img_rejects, lv, img, ctx, n, len(results), failing)
    tag = "inconclusive" if verdict != "biased" else "caveat (the rejection stands)"
    messages = [head] + [f"{tag}: {x}" for x in why] + [_level_line(x) for x in results] + [_coverage_line(results, covered)]
    messages.append(f"reference precision: differences within {ctx.precision:.3g} x |reference| are not significant ({ctx.precision_note})")
    messages += list(ctx.messages)
    if not ctx.screen:
        messages.append("screen off: every varying element is t-tested; on skewed Monte Carlo noise this false-alarms far above alpha")
    p_lv = lv.p_map[np.isfinite(lv.p_map)]
    from .. import __version__

    return CheckResult(
        verdict=verdict, statistic=lv.statistic, p_value=float(p_global), correction=ctx.correction, alpha=alpha,
        n_tests=lv.n_tested + lv.n_constant, failing_share=failing / n_judged if n_judged else 0.0, messages=tuple(messages),
        p_map=lv.p_map, p_adjusted=lv.p_adjusted, test=ctx.test, tile=lv.tile, n=n, n_reference=n_reference, failing=failing,
        pixel_p_value=min(1.0, min(x.p_value * alpha / x.alpha for x in results)),
        raw_failing_share=float((p_lv < alpha).mean()) if p_lv.size else 0.0, zero_variance=int((~(v1 > 0)).sum()),
        zero_variance_failing=sum(x.failing for x in results if x.n_constant),
        image_p_value=None if img is None else img.p_value, image_statistic=None if img is None else img.statistic,
        image_bias=None if img is None else img.relative_bias, skipped=ctx.skipped, t_map=lv.t_map,
        method=METHOD.format(rho=SKEW_RHO) + f"; screen rule {ctx.screen or 'off'}; {ctx.test}", levels=tuple(results), inconclusive_reasons=tuple(why),
        renders_needed=need, uncovered=int((~covered).sum()), image_skewness=None if img is None else img.skewness,
        image_testable=None if img is None else img.testable, rejected_by=rejected_by, coverage=coverage_of(results, covered),
        reference_precision=ctx.precision, reference_spp=ctx.reference_spp, inputs=dict(ctx.inputs),
        reference_digest=ctx.reference_digest, toolkit_version=__version__,
    )
