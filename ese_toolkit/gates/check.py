"""The bias gate, :func:`check`: is a set of renders unbiased against a reference?

Stages: read the renders into per-element moments at every tile level
(:mod:`.inputs`), test each level (:mod:`.levels`: pooled-skewness screen,
t-tests, constant-tile bounds), test the whole-image mean (:mod:`.image`),
and combine the families into a three-way verdict (:class:`~.result.CheckResult`).

The method
----------
Monte Carlo pixel estimates are skewed, zero-inflated and firefly-prone,
and a t-test's tail at the z of a per-pixel multiple test (about 4.5) is
far off for them (:mod:`ese_toolkit.gates.screen`). So the renders are
tested at several scales, each only where the t-test can be trusted:

- **Tile levels** (``tile="auto"``: :data:`AUTO_LEVELS`, those with
  at least 2 x 2 tiles in the image): at each size
  ``k`` the ``k x k`` tile means of every render are the elements.
  An element is t-tested (Student, or Welch when the reference's
  variance is known [1]_) when the skewness *pooled over its
  neighbourhood* passes the Edgeworth screen at the level's ``z``
  (:func:`~ese_toolkit.gates.screen.skew_testable`); averaging ``k x k``
  independent pixels divides the skewness by ``k``. A tile whose every
  pixel is constant over the renders and unlike the reference is
  judged by the non-negativity bound (:mod:`ese_toolkit.gates.constant`;
  upper bound ``max_value``, default the largest value seen). Each level
  is corrected by ``correction`` within itself and run at
  ``alpha * (1 - IMAGE_SHARE) / L`` (Bonferroni over the ``L`` levels that fit).
- **Whole image** (``image_test``): a t-test of the N per-render image
  means at ``alpha * IMAGE_SHARE``, screened the same way (pooled
  skewness of the image mean from the pixels' third cumulants); it
  catches a small bias spread over every pixel and is immune to pixel
  correlation.

Verdict: ``"biased"`` when any family rejects; else ``"inconclusive"``
when the data cannot support a calibrated test (the image mean is too
skewed at this N, more than :data:`UNCOVERED_SHARE` of the pixels are
untested at every level, or a reason in ``inconclusive_reasons``), with
``renders_needed`` estimated from the measured skewness; else
``"unbiased"``. The measured false-alarm and power rates are in
``docs/ci.md`` (``benchmarks/calibrate_gates.py``).

References
----------
.. [1] A. Jung, J. Hanika, C. Dachsbacher. Detecting Bias in Monte Carlo
   Renderers using Welch's t-test. JCGT 9(2), 2020.
.. [2] P. Hall. Inverting an Edgeworth expansion. Annals of Statistics
   11(2), 1983.
.. [3] Z. Šidák. Rectangular confidence regions for the means of
   multivariate normal distributions. JASA 62(318), 1967.
.. [4] Y. Benjamini, Y. Hochberg. Controlling the false discovery rate.
   JRSS B 57(1), 1995.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from typing import Any

import numpy as np

from .._validate import check_choice, check_positive_int, check_probability
from ..color import COLOR_MODES
from ..errors import InputError
from .constant import constant_log_bound, tile_constant_log_bound
from .corrections import CORRECTIONS
from .image import ImageTest, image_mean_test
from .inputs import ReferenceSet, RenderSet, read_reference_set, read_renders
from .levels import LevelInput, covered_pixels, test_level
from .pixel import TESTS
from .result import CheckResult, LevelResult, save_failure
from .screen import SKEW_RHO

__all__ = ["AUTO_LEVELS", "IMAGE_SHARE", "UNCOVERED_SHARE", "METHOD", "check"]

#: Tile sizes ``tile="auto"`` tests, each at a Bonferroni share of alpha (sizes with fewer than 2x2 tiles are dropped).
AUTO_LEVELS = (1, 2, 4, 8, 16, 32, 64)
#: Share of alpha given to the whole-image test (the tile levels share the rest).
IMAGE_SHARE = 0.5
#: Largest share of pixels no level may test before the verdict is inconclusive.
UNCOVERED_SHARE = 0.5
#: The procedure, as named in the results.
METHOD = (
    "multi-scale tile t-tests (levels at Bonferroni shares of alpha) screened by pooled skewness "
    "(Edgeworth tail error <= {rho} at each level's z), constant tiles judged by the non-negativity bound, "
    "whole-image t-test of the per-render means screened the same way"
)


def check(
    renders: Any,
    reference: Any = None,
    *,
    alpha: float = 0.01,
    correction: str = "sidak",
    test: str = "auto",
    reference_std: Any = None,
    reference_n: int | None = None,
    reference_runs: Any = None,
    tile: int | str | None = "auto",
    screen: bool = True,
    image_test: bool = True,
    max_value: float | None = None,
    inconclusive_reasons: Sequence[str] = (),
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    reference_layer: str | None = None,
    reference_channels: Sequence[str] | None = None,
    color: str = "luminance",
    save_dir: str | PathLike | None = None,
    progress: Any = False,
) -> CheckResult:
    r"""Test whether a set of renders is unbiased against a reference (the bias gate).

    The method (tile levels, the whole image, the verdict) is described in
    the module's docstring, :mod:`ese_toolkit.gates.check`, with its references.

    Parameters
    ----------
    renders
        A folder, glob, list of paths, ``N x H x W (x C)`` array, list of
        arrays, or an :class:`~ese_toolkit.analysis.Analysis` (its renders
        are re-read from its input folder when it exists; otherwise the
        verdict is inconclusive: mean and std alone cannot be screened).
    reference
        The reference image (path or array); ``None``: the mean of
        ``reference_runs``, else ``reference.exr`` beside the renders.
    alpha
        Significance level of the whole gate. Default 0.01.
    correction
        A key of :data:`~ese_toolkit.gates.CORRECTIONS`, within each level.
    test
        ``"auto"``, ``"t"`` or ``"welch"`` (:data:`~ese_toolkit.gates.TESTS`).
    reference_std, reference_n
        The reference's per-pixel std image (of its per-sample estimates)
        and its sample count: they enable Welch. In luminance mode an RGB std
        is reduced to the upper bound ``sum_c w_c q_c``.
    reference_runs
        Instead: independent reference renders; their mean is the reference
        and their variance (and skewness, screened too) enters Welch.
    tile
        ``"auto"`` (default): the levels :data:`AUTO_LEVELS`; an integer
        ``K``: the single level ``K``; ``None``: per pixel only.
    screen
        Apply the pooled-skewness screen (default). ``False`` t-tests every
        varying element: the naive test, miscalibrated on skewed noise.
    image_test
        Also test the whole-image mean.
    max_value
        Upper bound on a pixel value for the constant-region bound below the
        reference (default: the largest value seen in renders and reference).
    inconclusive_reasons
        Reasons from outside that make an otherwise unbiased verdict
        inconclusive. Renders that are not independent (duplicate pixels or
        correlated errors, :mod:`ese_toolkit.independence`) make every verdict
        inconclusive: the tests assume independent renders.
    layer, channels, color
        What to read; ``"luminance"`` (one test per element) or ``"rgb"``.
        Resolved once per run (:func:`ese_toolkit.analysis.layout.resolve_layout`).
    reference_layer, reference_channels
        What to read from the reference; default: the renders' choice, else
        its only R,G,B layer.
    save_dir
        When given and the verdict is not unbiased, write the p-value maps,
        the plot and the JSON verdict there (prefixed, never overwriting).
    progress
        Show a progress bar while reading.

    Returns
    -------
    CheckResult

    Raises
    ------
    InputError
        Bad arguments, no reference, mismatched sizes, fewer than 2 usable renders.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> ref = np.ones((16, 16))
    >>> check(ref + rng.normal(0, 0.2, (30, 16, 16)), ref).verdict
    'unbiased'
    >>> check(1.1 * ref + rng.normal(0, 0.2, (30, 16, 16)), ref).verdict
    'biased'
    """
    alpha = check_probability("alpha", alpha)
    check_choice("correction", correction, CORRECTIONS)
    check_choice("color", color, COLOR_MODES)
    levels, chosen, reference_n = _options(tile, test, reference, reference_std, reference_n, reference_runs)
    if max_value is not None and not (np.isfinite(max_value) and max_value > 0):
        raise InputError(f"max_value must be a positive number; got {max_value!r}")
    opts = {"layer": layer, "channels": tuple(channels) if channels is not None else None, "color": color}
    from ..analysis import Analysis

    if isinstance(renders, Analysis):
        src = _analysis_source(renders, reference)
        if src is None:
            return _bare_analysis(renders, alpha=alpha, correction=correction, test=chosen)
        renders, reference = src
    s = read_renders(renders, reference, levels=levels, progress=progress, find_reference=reference_runs is None,
                     reference_layer=reference_layer, reference_channels=reference_channels, **opts)
    r = read_reference_set(s, reference, reference_std, reference_n, reference_runs, chosen, levels=levels, **opts)
    blocking = tuple(_diagnostics(s))
    img_share = IMAGE_SHARE if image_test else 0.0
    results, covered = _test_levels(s, r, levels, alpha=alpha * (1 - img_share), correction=correction, screen=screen, max_value=max_value)
    img = _image(s, r, alpha * img_share, screen) if image_test else None
    result = _verdict(s, r, results, covered, img, alpha=alpha, correction=correction, test=chosen, reasons=(*blocking, *inconclusive_reasons), blocking=bool(blocking), screen=screen)
    if save_dir is not None and not result.passed:
        save_failure(result, save_dir, f"check-{s.label}")
    return result


def _diagnostics(s: RenderSet) -> list[str]:
    """Independence (an inconclusive reason when violated) and self-convergence (a message) from the read pass."""
    from ..independence import independence
    from ..rates import bias_message

    pm = s.moments
    ind = independence(pm.digests, pm.pair_index, pm.pair_sq_diff, float(np.sum(pm.variance)), files=pm.names)
    if pm.self_convergence is not None:
        s.messages.append(bias_message(pm.self_convergence))
    return [] if ind.independent else [ind.message]


def _options(tile, test, reference, reference_std, reference_n, reference_runs):
    """Validate the tile and test options; return ``(levels, chosen test, reference_n)``."""
    check_choice("test", test, TESTS)
    if isinstance(tile, str) and tile != "auto":
        raise InputError(f"tile must be a positive integer, 'auto' or None; got {tile!r}")
    levels = AUTO_LEVELS if tile == "auto" else (1,) if tile is None else (check_positive_int("tile", tile),)
    if reference_n is not None:
        reference_n = check_positive_int("reference_n", reference_n, minimum=2)
    if reference_std is not None and reference_runs is not None:
        raise InputError("give the reference's variance either as reference_std or as reference_runs, not both")
    if reference_runs is not None and reference is not None:
        raise InputError("with reference_runs the reference is the runs' mean; do not give a reference image too")
    if reference_std is not None and reference_n is None:
        raise InputError("reference_std needs reference_n, the number of samples the reference averages")
    if reference_n is not None and reference_std is None:
        raise InputError("reference_n only applies with reference_std")
    has_var = reference_std is not None or reference_runs is not None
    if test == "welch" and not has_var:
        raise InputError("test='welch' needs the reference's variance: reference_std with reference_n, or reference_runs")
    chosen = ("welch" if has_var else "t") if test == "auto" else test
    return tuple(levels), chosen, reference_n


def _analysis_source(an, reference) -> tuple[Any, Any] | None:
    """The renders (and reference) a saved or in-memory analysis was made from, when they are still on disk."""
    from pathlib import Path

    src = an.options.get("input")
    if not src or not isinstance(src, str) or not (Path(src).exists() or any(c in src for c in "*?[")):
        return None
    if reference is None:
        label = an.options.get("reference")
        if label and label not in ("mean of the renders", "array") and Path(str(label)).is_file():
            reference = label
    return src, reference


def _bare_analysis(an, *, alpha: float, correction: str, test: str) -> CheckResult:
    """An analysis without its renders: mean and std cannot be screened for skewness, so say so."""
    why = (
        "a saved analysis holds per-pixel mean and std only, and its renders are not at hand: "
        "the skewness screen and the constant-region bound need the renders; run check on the render folder"
    )
    empty = np.full((an.height, an.width, 1), np.nan)
    return CheckResult(
        verdict="inconclusive", statistic=0.0, p_value=1.0, correction=correction, alpha=alpha, n_tests=0, failing_share=0.0,
        messages=(f"inconclusive: {why}",), p_map=empty, p_adjusted=empty, test=test, tile=None, n=an.n, n_reference=None,
        failing=0, pixel_p_value=1.0, raw_failing_share=0.0, zero_variance=0, zero_variance_failing=0, image_p_value=None,
        image_statistic=None, image_bias=None, skipped=tuple(an.skipped), t_map=empty, method="none (no renders)",
        inconclusive_reasons=(why,),
    )


def _levels_for(levels: Sequence[int], shape: tuple[int, int]) -> list[int]:
    out = [k for k in levels if k == 1 or min(shape) >= 2 * k]
    return out or [min(levels)]


def _test_levels(s: RenderSet, r: ReferenceSet, levels, *, alpha, correction, screen, max_value) -> tuple[list[LevelResult], np.ndarray]:
    """Every level's result and the ``H x W`` mask of pixels some level covers."""
    pm = s.moments
    m1, v1, g1 = pm.at_tile(1)
    ref1 = r.at(1)[0]
    varying = v1 > 0
    logb = None
    if pm.min_value >= 0 and float(np.min(ref1)) >= 0:
        bound = max_value if max_value is not None else max(pm.max_value, r.max_value)
        logb = constant_log_bound(m1, ref1, pm.n, bound)
    else:
        s.messages.append("negative values: the constant-region bound needs non-negative estimates, constant tiles are not judged")
    ks = _levels_for(levels, s.shape)
    alpha_k = alpha / len(ks)  # Bonferroni over the levels that fit the image
    results, covered = [], np.zeros(s.shape, bool)
    for k in ks:
        m, v, g = pm.at_tile(k)
        rm, rv, rg = r.at(k)
        const, lb = tile_constant_log_bound(varying, logb if logb is not None else np.zeros(m1.shape), k)
        x = LevelInput(
            k, pm.n, m, v, g, rm, rv, r.n if rv is not None else None, const, lb if logb is not None else None,
            rg, r.n if rg is not None else None, v1, g1,
        )
        res, cov = test_level(x, alpha=alpha_k, correction=correction, screen=screen)
        results.append(res)
        covered |= covered_pixels(cov, k, s.shape)
    return results, covered


def _image(s: RenderSet, r: ReferenceSet, alpha: float, screen: bool) -> ImageTest:
    from .image import image_mean_skewness

    pm = s.moments
    g = None
    if screen:
        _, v1, g1 = pm.at_tile(1)
        g = image_mean_skewness(pm.image_means, v1, g1)
    rn = r.n if r.image_var is not None else None
    return image_mean_test(pm.image_means, r.image_mean, reference_variance=r.image_var, reference_n=rn, skewness=g, alpha=alpha)


def _reasons(s: RenderSet, results, covered, img, extra) -> tuple[list[str], int | None]:
    """Why the data cannot support a calibrated verdict, and how many renders would settle it."""
    reasons, needs = [str(x) for x in extra], []  # the one place outside reasons (e.g. independence) enter
    if img is not None and not img.testable:
        reasons.append(
            f"the whole-image mean is too skewed for a calibrated test at N = {s.n} (pooled skewness {img.skewness:.3g}); "
            f"about {img.renders_needed} renders (or {img.renders_needed / s.n:.2g}x the samples per render) would settle it"
        )
        needs.append(img.renders_needed)
    h, w = s.shape
    unc = int((~covered).sum())
    if unc > UNCOVERED_SHARE * h * w:
        cand = [lv for lv in results if lv.renders_needed]
        best = min(cand, key=lambda lv: lv.renders_needed) if cand else None
        hint = (
            f"; about {best.renders_needed} renders (or {best.renders_needed / s.n:.2g}x the samples per render) would make the {best.tile}x{best.tile} tiles testable"
            if best else ""
        )
        reasons.append(f"{unc} of {h * w} pixels ({unc / (h * w):.1%}) are untested at every tile level (too skewed for N = {s.n}, or constant and undecided by the bound){hint}")
        if best:
            needs.append(best.renders_needed)
    return reasons, (max(needs) if needs else None)


def _primary(results: list[LevelResult], biased: bool) -> LevelResult:
    """The level whose maps are reported: the most significant when biased, else the finest tested."""
    if biased:
        return min(results, key=lambda lv: lv.p_value / lv.alpha)
    return next((lv for lv in results if lv.n_tested), results[0])


def _level_line(lv: LevelResult) -> str:
    word = "tiles" if lv.tile > 1 else "pixels"
    size = f"{lv.tile}x{lv.tile} " if lv.tile > 1 else ""
    return (
        f"{size}{word}: {lv.n_tested} of {lv.n_elements} t-tested, {lv.n_constant} constant judged by the bound, "
        f"{lv.untestable} too skewed (pooled |g| 99th pct {lv.skewness:.3g}, z {lv.z:.2f}); "
        f"{lv.failing} fail, smallest corrected p = {lv.p_value:.3g} at alpha {lv.alpha:.3g}"
    )


def _verdict(s, r, results, covered, img, *, alpha, correction, test, reasons, screen, blocking=False) -> CheckResult:
    # ``blocking``: the tests' assumptions fail (renders not independent): no verdict but inconclusive.
    fams = [(lv.p_value, lv.alpha) for lv in results]
    if img is not None and img.testable:
        fams.append((img.p_value, alpha * IMAGE_SHARE))
    biased = any(p < a for p, a in fams)
    p_global = min(1.0, min(p * alpha / a for p, a in fams)) if fams else 1.0
    why, need = _reasons(s, results, covered, img, reasons)
    verdict = "inconclusive" if blocking else "biased" if biased else ("inconclusive" if why else "unbiased")
    lv = _primary(results, biased)
    failing = sum(x.failing for x in results)
    n_judged = sum(x.n_tested + x.n_constant for x in results)
    head = f"{verdict}: {failing} elements fail over {len(results)} tile level(s) ({correction} within each level)"
    if blocking:  # the counts mean nothing when the renders are copies of each other
        head = f"inconclusive: the renders are not independent, so no test can be trusted (as if independent: {failing} elements fail over {len(results)} tile level(s))"
    if img is not None:
        head += f"; whole-image mean {img.relative_bias:+.3%} vs reference, p = {img.p_value:.3g}" + ("" if img.testable else " (too skewed to trust)")
    messages = [head] + [f"inconclusive: {x}" for x in why] + [_level_line(x) for x in results] + s.messages
    unc = int((~covered).sum())
    if unc and not any("untested at every tile level" in x for x in why):
        messages.append(f"{unc} of {covered.size} pixels are untested at every tile level (too skewed, or constant and undecided); only the whole-image test covers them")
    if not screen:
        messages.append("screen off: every varying element is t-tested; on skewed Monte Carlo noise this false-alarms far above alpha")
    pm = s.moments
    v1 = pm.at_tile(1)[1]
    p_lv = lv.p_map[np.isfinite(lv.p_map)]
    return CheckResult(
        verdict=verdict,
        statistic=lv.statistic,
        p_value=float(p_global),
        correction=correction,
        alpha=alpha,
        n_tests=lv.n_tested + lv.n_constant,
        failing_share=failing / n_judged if n_judged else 0.0,
        messages=tuple(messages),
        p_map=lv.p_map,
        p_adjusted=lv.p_adjusted,
        test=test,
        tile=lv.tile,
        n=pm.n,
        n_reference=r.n,
        failing=failing,
        pixel_p_value=min(1.0, min(x.p_value * alpha / x.alpha for x in results)),
        raw_failing_share=float((p_lv < alpha).mean()) if p_lv.size else 0.0,
        zero_variance=int((~(v1 > 0)).sum()),
        zero_variance_failing=sum(x.failing for x in results if x.n_constant),
        image_p_value=None if img is None else img.p_value,
        image_statistic=None if img is None else img.statistic,
        image_bias=None if img is None else img.relative_bias,
        skipped=tuple(pm.skipped),
        t_map=lv.t_map,
        method=METHOD.format(rho=SKEW_RHO) + f"; {test}",
        levels=tuple(results),
        inconclusive_reasons=tuple(why),
        renders_needed=need,
        uncovered=int((~covered).sum()),
        image_skewness=None if img is None else img.skewness,
        image_testable=None if img is None else img.testable,
    )
