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

- **Reference precision** (:mod:`.precision`): every difference is shrunk
  toward 0 by ``reference_precision * |reference|`` before it is divided by
  its standard error, so the last bits of a float32 reference summed over
  its spp never make a verdict.
- **Identical renders** (:mod:`.identical`): N copies of one image are
  tested as one draw against the reference's own variance when it is known,
  else the run stops with a setup error; never a pass.

Verdict (:mod:`.verdict`): ``"biased"`` when any family rejects (the head
line names it, ``rejected_by``); else ``"inconclusive"``
when the data cannot support a calibrated test (the image mean is too
skewed at this N, more than :data:`UNCOVERED_SHARE` of the pixels are
untested at every level, or a reason in ``inconclusive_reasons``), with
``renders_needed`` estimated from the measured skewness; else
``"unbiased"``. Every verdict states its coverage per level. The measured
false-alarm and power rates are in ``docs/ci.md`` (``benchmarks/calibrate_gates.py``).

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
from dataclasses import replace
from os import PathLike
from typing import Any

import numpy as np

from .._validate import check_choice, check_positive_int, check_probability
from ..color import COLOR_MODES
from ..errors import InputError
from .corrections import CORRECTIONS
from .identical import all_identical, identical_tests, refuse_identical
from .image import ImageTest, image_mean_test
from .inputs import ReferenceSet, GateRenders, read_reference_set, read_renders
from .multiscale import test_tile_levels
from .pixel import TESTS, equals_reference
from .precision import ReferenceInfo, reference_info, resolve_precision
from .result import CheckResult, LevelResult, save_failure
from .screen import DEFAULT_RULE, SKEW_RULES
from .verdict import IMAGE_SHARE, METHOD, UNCOVERED_SHARE, VerdictContext, build_result

__all__ = ["AUTO_LEVELS", "IMAGE_SHARE", "UNCOVERED_SHARE", "METHOD", "check"]

#: Tile sizes ``tile="auto"`` tests, each at a Bonferroni share of alpha (sizes with fewer than 2x2 tiles are dropped).
AUTO_LEVELS = (1, 2, 4, 8, 16, 32, 64)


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
    screen: bool | str = True,
    image_test: bool = True,
    max_value: float | None = None,
    inconclusive_reasons: Sequence[str] = (),
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    reference_layer: str | None = None,
    reference_channels: Sequence[str] | None = None,
    color: str = "luminance",
    reference_precision: float | None = None,
    reference_spp: float | None = None,
    save_dir: str | PathLike | None = None,
    progress: Any = False,
    input_transfer: str | None = None,
    workers: int | None = None,
    dask: Any = None,
    cache_dir: str | PathLike | None = None,
    fresh: bool = False,
    spill_dir: str | PathLike | None = None,
    crop: Sequence[int] | None = None,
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
        verdict is inconclusive: mean and std alone cannot be screened);
        or a :class:`~.inputs.GateRenders` already read (``compare``'s rider, :mod:`.candidate`).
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
        Apply the pooled-skewness screen (default), with the rule
        :data:`~ese_toolkit.gates.screen.DEFAULT_RULE`, or the one a key of
        :data:`~ese_toolkit.gates.screen.SKEW_RULES` names. ``False`` t-tests every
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
    reference_precision
        A difference within ``reference_precision * |reference|`` is not
        significant. Default: from the reference's storage and spp
        (:func:`~ese_toolkit.gates.precision.accumulation_precision`).
    reference_spp
        The reference's spp (default: its sidecar or header), for the default
        precision and the reference's noise in the self-convergence floor.
    save_dir
        When given and the verdict is not unbiased, write the p-value maps,
        the plot and the JSON verdict there (prefixed, never overwriting).
    progress
        Show a progress bar while reading.
    input_transfer
        How 8-bit or sRGB files are decoded: ``"srgb"``, ``"linear"``; ``None``:
        they are refused (:mod:`ese_toolkit.io.transfer`).
    workers, dask
        Local processes that read the renders (``None``: all cores; 1: this
        process), or Dask (``"local"``, an address, a Client), as for
        :func:`ese_toolkit.analyze`; the result does not depend on them, bit for bit.
    cache_dir, fresh
        Keep each chunk's moments there (:mod:`ese_toolkit.cache`), so a rerun
        reads only what changed; ``fresh``: ignore what it holds.
    spill_dir
        Keep each chunk's decoded planes in this folder, for
        ``analyze(renders, spill_dir=)`` to read instead of decoding the
        files again (how :func:`~ese_toolkit.gates.compare` decodes the candidate once).
    crop
        ``(x, y, w, h)`` in pixels of the data window: the renders and the
        reference are read of that region (:mod:`ese_toolkit.analysis.crop`),
        recorded in ``inputs["crop"]``; not with ``reference_std`` or
        ``reference_runs``; a cropped run does not use ``cache_dir``.

    Returns
    -------
    CheckResult

    Raises
    ------
    InputError
        Bad arguments, no reference, mismatched sizes, fewer than 2 usable
        renders; all renders identical, unless the reference's variance
        rejects them as one draw (then ``"biased"``).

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
    _check_scalars(correction, color, max_value, reference_spp, reference_precision)
    if isinstance(screen, str):
        check_choice("screen", screen, SKEW_RULES)
    levels, chosen, reference_n = _options(tile, test, reference, reference_std, reference_n, reference_runs)
    opts = {"layer": layer, "channels": tuple(channels) if channels is not None else None, "color": color}
    from ..analysis import Analysis

    if isinstance(renders, Analysis):
        src = _analysis_source(renders, reference)
        if src is None:
            return _bare_analysis(renders, alpha=alpha, correction=correction, test=chosen)
        renders, reference = src
    crop = _region(crop, reference_std, reference_runs)
    s = renders if isinstance(renders, GateRenders) else read_renders(renders, reference, levels=levels, progress=progress, find_reference=reference_runs is None,
                     reference_layer=reference_layer, reference_channels=reference_channels, input_transfer=input_transfer,
                     workers=workers, dask=dask, cache_dir=cache_dir if crop is None else None, fresh=fresh, spill_dir=spill_dir, crop=crop, **opts)
    r = read_reference_set(s, reference, reference_std, reference_n, reference_runs, chosen, levels=levels, **opts)
    ref_used = reference_runs if reference_runs is not None else (s.moments.found_reference if reference is None else reference)
    info = reference_info(ref_used, runs=reference_runs is not None, **(s.reference_args or {"layer": layer, "channels": opts["channels"]}))
    precision, note = resolve_precision(info, reference_precision=reference_precision, reference_spp=reference_spp)
    ref_spp = reference_spp if reference_spp is not None else info.spp
    blocking, identical = _diagnostics(s, r, ref_spp)
    ctx = VerdictContext(alpha, correction, chosen, _rule(screen), (*blocking, *inconclusive_reasons), bool(blocking) and not identical,
                         identical, precision, note, ref_spp, _inputs(renders, ref_used, s, reference_runs is not None), info.digest,
                         skipped=tuple(s.moments.skipped))
    img_share = IMAGE_SHARE if image_test else 0.0
    if identical:
        results, covered, img = _identical(s, r, ctx, precision)
    else:
        results, covered = test_tile_levels(s, r, levels, alpha=alpha * (1 - img_share), correction=correction, screen=screen,
                                        max_value=max_value, precision=precision)
        img = _image(s, r, alpha * img_share, screen, precision) if image_test else None
    ctx = replace(ctx, messages=tuple(s.messages))
    result = build_result(s.n, r.n, s.moments.at_tile(1)[1], results, covered, img, ctx)
    if identical and result.verdict != "biased":  # copies of one render never pass, whatever --inconclusive says
        refuse_identical(s.n, s.moments.digests[0], equal=False, bias=img.relative_bias, has_variance=True, z=img.statistic)
    if save_dir is not None and not result.passed:
        save_failure(result, save_dir, f"check-{s.label}")
    return result


def _diagnostics(s: GateRenders, r: ReferenceSet, ref_spp: float | None) -> tuple[list[str], bool]:
    """Independence (an inconclusive reason when violated), whether all renders are identical, and the
    self-convergence message (with the reference's own noise when it is known) from the read pass."""
    from ..independence import independence
    from ..rates import bias_message

    pm = s.moments
    ind = independence(pm.digests, pm.pair_index, pm.pair_sq_diff, float(np.sum(pm.variance)), files=pm.names)
    noise, how = _reference_noise(s, r, ref_spp)
    if pm.self_convergence is not None:
        margin = 2.0 * np.sqrt(2.0 / max(pm.mean.size, 1))  # two sd of the realized mean square over the pixels
        s.messages.append(bias_message(pm.self_convergence, reference_noise=noise, reference_noise_how=how, reference_noise_margin=margin))
    v = float(np.mean(pm.at_tile(1)[1]))
    if noise is not None and r.at(1)[1] is None and v > 0 and noise > 0.1 * v / pm.n:
        s.messages.append(
            f"the reference's own noise ({how}) is {noise / (v / pm.n):.2g}x the variance of the renders' mean, but the one-sample "
            "t-test takes the reference as exact: give its variance (reference_std with reference_n, or reference_runs) for Welch's test"
        )
    return ([] if ind.independent else [ind.message]), all_identical(pm.digests)


def _reference_noise(s: GateRenders, r: ReferenceSet, ref_spp: float | None) -> tuple[float | None, str]:
    """The reference's pixel-mean variance: from its own variance when given, else ``v x spp_render / spp_reference``."""
    rv = r.at(1)[1]
    if rv is not None and r.n:
        return float(np.mean(rv)) / r.n, f"its variance over {r.n} samples or runs"
    spp = s.moments.spp
    spp = spp[np.isfinite(spp)]
    if ref_spp is None or not spp.size:
        return None, ""
    v = float(np.mean(s.moments.at_tile(1)[1]))
    sr = float(np.median(spp))
    return v * sr / ref_spp, f"a render's variance x {sr:g}/{ref_spp:g} spp"


def _identical(s: GateRenders, r: ReferenceSet, ctx, precision: float) -> tuple[list[LevelResult], np.ndarray, ImageTest]:
    """All renders are one image: a setup error, or (the reference's variance known) the prediction tests of :mod:`.identical`."""
    pm = s.moments
    c, _, _ = pm.at_tile(1)
    ref, uv, _ = r.at(1)
    tol = precision * np.abs(ref)
    equal = bool(np.all(equals_reference(c, ref) | (np.abs(c - ref) <= tol)))
    rm = float(np.mean(ref))
    bias = (float(np.mean(c)) - rm) / rm if rm else float("nan")
    refuse_identical(pm.n, pm.digests[0], equal=equal, bias=bias, has_variance=uv is not None)
    level, img = identical_tests(c, ref, uv, r.n, tol=tol, image_tol=precision * np.abs(ref).mean(axis=(0, 1)),
                                 alpha_pixels=ctx.alpha * (1 - IMAGE_SHARE), alpha_image=ctx.alpha * IMAGE_SHARE, correction=ctx.correction)
    cov = np.isfinite(level.p_map).all(axis=2)
    return [replace(level, coverage=float(cov.mean()))], cov, img


def _region(crop: Any, reference_std: Any, reference_runs: Any) -> tuple[int, int, int, int] | None:
    """The checked crop; refused with a std image or reference runs (they are not read cropped)."""
    from ..analysis.crop import check_crop

    crop = check_crop(crop)
    if crop is not None and (reference_std is not None or reference_runs is not None):
        raise InputError("crop works with a reference image only, not with reference_std or reference_runs")
    return crop


def _inputs(renders: Any, reference: Any, s: GateRenders, runs: bool) -> dict[str, Any]:
    """What was tested, for verdict.json: the renders (source, names read) and the reference."""
    from ..io.discovery import is_pathlike

    src = s.moments.source.get("input") or (str(renders) if is_pathlike(renders) else "arrays")
    ref = str(reference) if is_pathlike(reference) else ("arrays" if reference is not None else None)
    return {"renders": str(src), "render_files": list(s.moments.names), "reference": ref, "reference_kind": "runs" if runs else "image",
            "crop": list(s.crop) if s.crop is not None else None}


def _rule(screen: bool | str) -> str | None:
    """The screen's rule by name (``None``: no screen)."""
    return (DEFAULT_RULE if screen is True else screen) if screen else None


def _check_scalars(correction, color, max_value, reference_spp, reference_precision) -> None:
    """Validate the options that are one value each."""
    check_choice("correction", correction, CORRECTIONS)
    check_choice("color", color, COLOR_MODES)
    if max_value is not None and not (np.isfinite(max_value) and max_value > 0):
        raise InputError(f"max_value must be a positive number; got {max_value!r}")
    if reference_spp is not None and not (np.isfinite(reference_spp) and reference_spp >= 1):
        raise InputError(f"reference_spp must be a number of samples >= 1; got {reference_spp!r}")
    resolve_precision(ReferenceInfo(), reference_precision=reference_precision, reference_spp=None)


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
    from .. import __version__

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
        inconclusive_reasons=(why,), toolkit_version=__version__,
    )


def _image(s: GateRenders, r: ReferenceSet, alpha: float, screen: bool, precision: float = 0.0) -> ImageTest:
    from .image import image_mean_skewness

    pm = s.moments
    g = None
    if screen:
        _, v1, g1 = pm.at_tile(1)
        g = image_mean_skewness(pm.image_means, v1, g1)
    rn = r.n if r.image_var is not None else None
    tol = precision * np.abs(r.at(1)[0]).mean(axis=(0, 1)) if precision else None
    return image_mean_test(pm.image_means, r.image_mean, reference_variance=r.image_var, reference_n=rn, skewness=g, alpha=alpha, tolerance=tol)
