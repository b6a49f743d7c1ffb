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

from ..spec import ReadSpec, read_options
from .._validate import check_choice, check_probability
from ..errors import InputError
from .corrections import CORRECTIONS
from .gather import AUTO_LEVELS, CheckInputs, check_read_options, gather_check
from .identical import identical_tests, refuse_identical
from .image import ImageTest, image_mean_test
from .inputs import GateRenders, ReferenceSet
from .multiscale import test_tile_levels
from .pixel import equals_reference
from .precision import ReferenceInfo, resolve_precision
from .result import CheckResult, LevelResult, check_output_folder, save_failure
from .screen import DEFAULT_RULE, SKEW_RULES, PixelCumulants
from .verdict import IMAGE_SHARE, METHOD, UNCOVERED_SHARE, VerdictContext, build_result

__all__ = ["AUTO_LEVELS", "IMAGE_SHARE", "UNCOVERED_SHARE", "METHOD", "CheckInputs", "check", "gather_check", "run_check", "check_run_options"]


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
    crop: Sequence[int] | None = None, read: ReadSpec | None = None,
) -> CheckResult:
    r"""Test whether a set of renders is unbiased against a reference (the bias gate).

    :func:`gather_check` reads the renders once and the reference (its
    options: the read options and ``test``, ``tile``, the reference's
    variance and spp), then :func:`run_check` tests at ``alpha`` (with
    ``correction``, ``screen``, ``image_test``, ``max_value``,
    ``inconclusive_reasons``, ``reference_precision``, ``save_dir``); see
    them for each parameter. Every option, and ``save_dir``, is checked
    before any file is read. The method and its references: the module's
    docstring. ``renders`` may be an :class:`~ese_toolkit.analysis.Analysis`:
    its renders are re-read from its input folder when it exists, else the
    verdict is inconclusive (mean and std alone cannot be screened).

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
    run = {"alpha": alpha, "correction": correction, "screen": screen, "image_test": image_test, "max_value": max_value,
           "inconclusive_reasons": tuple(inconclusive_reasons), "reference_precision": reference_precision, "save_dir": save_dir}
    run["alpha"] = check_run_options(**run)
    chosen = check_read_options(tile, test, reference, reference_std, reference_n, reference_runs)[1]
    renders, reference, bare = _unwrap_analysis(renders, reference, alpha=run["alpha"], correction=correction, test=chosen)
    if bare is not None:
        return bare
    if save_dir is not None:
        check_output_folder(save_dir, inputs=(renders, reference_runs), what="save_dir", hint="choose another save_dir")
    read = read_options(read, layer=layer, channels=channels, reference_layer=reference_layer, reference_channels=reference_channels,
                        color=color, input_transfer=input_transfer, crop=crop)
    inputs = gather_check(renders, reference, test=test, tile=tile, reference_std=reference_std, reference_n=reference_n,
                          reference_runs=reference_runs, reference_spp=reference_spp, progress=progress, workers=workers, dask=dask,
                          cache_dir=cache_dir, fresh=fresh, **read)
    return run_check(inputs, **run)


def check_run_options(*, alpha: float, correction: str, screen: bool | str, image_test: bool, max_value: float | None,
                      inconclusive_reasons: Sequence[str], reference_precision: float | None, save_dir: Any) -> float:
    """Validate :func:`run_check`'s options (before any work); return ``alpha`` as a float."""
    alpha = check_probability("alpha", alpha)
    check_choice("correction", correction, CORRECTIONS)
    if max_value is not None and not (np.isfinite(max_value) and max_value > 0):
        raise InputError(f"max_value must be a positive number; got {max_value!r}")
    resolve_precision(ReferenceInfo(), reference_precision=reference_precision, reference_spp=None)
    if isinstance(screen, str):
        check_choice("screen", screen, SKEW_RULES)
    if isinstance(inconclusive_reasons, str):
        raise InputError("inconclusive_reasons must be a sequence of reasons, not one string")
    if not isinstance(image_test, (bool, np.bool_)):
        raise InputError(f"image_test must be True or False; got {image_test!r}")
    if save_dir is not None and not isinstance(save_dir, (str, PathLike)):
        raise InputError(f"save_dir must be a folder path or None; got {type(save_dir).__name__}")
    return alpha


def run_check(
    inputs: CheckInputs,
    *,
    alpha: float = 0.01,
    correction: str = "sidak",
    screen: bool | str = True,
    image_test: bool = True,
    max_value: float | None = None,
    inconclusive_reasons: Sequence[str] = (),
    reference_precision: float | None = None,
    save_dir: str | PathLike | None = None,
) -> CheckResult:
    """Test gathered renders (:func:`gather_check`) at ``alpha``: the tile levels, the whole image and the verdict.

    ``inputs`` is not changed, so it can be tested again (another alpha,
    correction or screen) without reading anything.

    Parameters
    ----------
    inputs
        The renders' moments and the reference, read once.
    alpha
        Significance level of the whole gate. Default 0.01.
    correction
        A key of :data:`~ese_toolkit.gates.CORRECTIONS`, within each level.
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
        inconclusive (renders that are not independent always do).
    reference_precision
        A difference within ``reference_precision * |reference|`` is not
        significant. Default: from the reference's storage and spp
        (:func:`~ese_toolkit.gates.precision.accumulation_precision`).
    save_dir
        When given and the verdict is not unbiased, write the p-value maps,
        the plot and the JSON verdict there (prefixed, never overwriting).
    """
    alpha = check_run_options(alpha=alpha, correction=correction, screen=screen, image_test=image_test, max_value=max_value,
                              inconclusive_reasons=inconclusive_reasons, reference_precision=reference_precision, save_dir=save_dir)
    s, r = inputs.renders, inputs.reference
    precision, note = resolve_precision(inputs.info, reference_precision=reference_precision, reference_spp=inputs.reference_spp)
    ctx = VerdictContext(alpha, correction, inputs.test, _rule(screen), (*inputs.blocking, *inconclusive_reasons),
                         bool(inputs.blocking) and not inputs.identical, inputs.identical, precision, note, inputs.spp, dict(inputs.inputs),
                         inputs.info.digest, skipped=tuple(s.moments.skipped))
    notes: tuple[str, ...] = ()
    img_share = IMAGE_SHARE if image_test else 0.0
    if inputs.identical:
        results, covered, img = _identical(s, r, ctx, precision)
    else:
        _, v1, g1 = s.moments.at_tile(1)
        pixels = PixelCumulants(v1, g1) if (screen and g1 is not None) else None  # shared by the levels and the image test
        results, covered, notes = test_tile_levels(s, r, inputs.levels, alpha=alpha * (1 - img_share), correction=correction,
                                                   screen=screen, max_value=max_value, precision=precision, pixels=pixels)
        img = _image(s, r, alpha * img_share, screen, precision, pixels) if image_test else None
    ctx = replace(ctx, messages=(*inputs.messages, *notes))
    result = build_result(s.n, r.n, s.moments.at_tile(1)[1], results, covered, img, ctx)
    if inputs.identical and result.verdict != "biased":  # copies of one render never pass, whatever --inconclusive says
        refuse_identical(s.n, s.moments.digests[0], equal=False, bias=img.relative_bias, has_variance=True, z=img.statistic)
    if save_dir is not None and not result.passed:
        save_failure(result, save_dir, f"check-{s.label}")
    return result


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


def _rule(screen: bool | str) -> str | None:
    """The screen's rule by name (``None``: no screen)."""
    return (DEFAULT_RULE if screen is True else screen) if screen else None


def _unwrap_analysis(renders: Any, reference: Any, *, alpha: float, correction: str, test: str) -> tuple[Any, Any, CheckResult | None]:
    """An :class:`~ese_toolkit.analysis.Analysis` as its renders and reference on disk, or (not at hand) the inconclusive result of ``test``."""
    from ..analysis import Analysis

    if not isinstance(renders, Analysis):
        return renders, reference, None
    src = _analysis_source(renders, reference)
    if src is None:
        return renders, reference, _bare_analysis(renders, alpha=alpha, correction=correction, test=test)
    return (*src, None)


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


def _image(s: GateRenders, r: ReferenceSet, alpha: float, screen: bool, precision: float = 0.0, pixels: PixelCumulants | None = None) -> ImageTest:
    from .image import image_mean_skewness

    pm = s.moments
    g = None
    if screen:
        _, v1, g1 = pm.at_tile(1)
        g = image_mean_skewness(pm.image_means, v1, g1, pixels=pixels)
    rn = r.n if r.image_var is not None else None
    tol = precision * np.abs(r.at(1)[0]).mean(axis=(0, 1)) if precision else None
    return image_mean_test(pm.image_means, r.image_mean, reference_variance=r.image_var, reference_n=rn, skewness=g, alpha=alpha, tolerance=tol)
