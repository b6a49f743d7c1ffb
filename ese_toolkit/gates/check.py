"""The bias gate, :func:`check`: is a set of renders unbiased against a reference?

Stages: read the renders into per-element moments (:mod:`.pixel`), read the
reference, choose the tile size, test the elements, test the whole image
(:mod:`.image`), and combine the levels into a :class:`~.result.CheckResult`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from typing import Any

import numpy as np

from .._validate import check_choice, check_positive_int, check_probability
from ..color import COLOR_MODES, LUMINANCE, to_scalar
from ..errors import InputError
from .corrections import CORRECTIONS, correct
from .image import image_mean_test
from .pixel import (
    AUTO_TILES,
    AUTO_UNTESTABLE_SHARE,
    TESTS,
    PixelMoments,
    equals_reference,
    pixel_moments,
    t_test,
    t_testable,
    tile_means,
    tile_variance_of_mean,
)
from .result import CheckResult, input_label, save_failure

__all__ = ["check", "scalar_std"]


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
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    color: str = "luminance",
    save_dir: str | PathLike | None = None,
    progress: Any = False,
) -> CheckResult:
    r"""Test whether a set of renders is unbiased against a reference (the bias gate).

    Per pixel ``i`` (and channel), with the renders' mean ``m_i``, sample
    variance ``s_i^2`` and count ``N``:

    - ``test="t"``: ``t_i = (m_i - r_i) / sqrt(s_i^2 / N)``, ``N - 1``
      degrees of freedom (the reference ``r`` taken as exact);
    - ``test="welch"``: ``t_i = (m_i - r_i) / sqrt(s_i^2 / N + q_i^2 / M)``
      with the reference's std ``q_i`` over ``M`` samples and
      Welch-Satterthwaite degrees of freedom [2]_;

    two-sided p-values, corrected by ``correction`` over the testable
    pixels. A pixel whose renders all agree (zero variance, e.g. a black
    background) gets ``p = 1`` when its mean equals the reference (to 1e-6
    relative, float32 storage). Otherwise a t-test cannot judge it: all N
    renders equal and unlike the reference happens to an unbiased renderer
    whenever a pixel's contribution is rarer than 1/N (a light seen through a
    gap, a caustic at 1 spp). Such pixels, and pixels too skewed for the
    t-test's normal approximation (Cochran's rule, :func:`t_testable`), are
    *untestable*: NaN in ``p_map``, named in the messages, and left to the
    whole-image test. ``tile="auto"`` (default) picks the smallest tile size
    in :data:`AUTO_TILES` at which at most 1% of the tiles are untestable:
    averaging ``k x k`` pixels divides the skewness of independent pixels by
    ``k``, which is what makes low-spp path-traced renders testable at all.

    The pass rule (the default is calibrated and powerful): the set is
    *biased* when the smallest corrected per-pixel p-value is below ``alpha``
    - equivalently, when any pixel fails after correction. Under the null
    (every pixel unbiased) Šidák and Bonferroni bound the chance that any
    pixel fails by ``alpha`` (Šidák exactly for independent pixels, and by
    Šidák's inequality for correlated Gaussian t-statistics; the BH global
    test is Simes' test, at most ``alpha`` under independence or positive
    dependence) [3]_ [4]_. A share-of-pixels rule such as Mitsuba 3's
    "pass when >= 99.75% of pixels pass" [5]_ is calibrated too but throws
    power away: a bias confined to fewer than 0.25% of the pixels (a
    caustic, an edge) never fails. The failing share is reported alongside.
    Per-pixel tests are weak against a small bias spread over the whole
    image (at N = 40 and noise 0.2 a 3% offset moves each pixel's t by about
    1), so with ``image_test`` (default) one more test runs on the N
    per-render whole-image means: it is a t-test on independent renders, so
    correlation between pixels (MCMC, denoisers) cannot miscalibrate it. The
    two levels are combined by Bonferroni: each is run at ``alpha / 2``.

    Parameters
    ----------
    renders
        A folder, glob, list of paths, ``N x H x W (x C)`` array, list of
        arrays, or an :class:`~ese_toolkit.analysis.Analysis` (its mean and
        std images; no tiles, no whole-image test).
    reference
        The reference image (path or array); ``None``: the mean of
        ``reference_runs``, else ``reference.exr`` beside the renders.
    alpha
        Significance level of the whole gate: the chance that an unbiased
        set fails. Default 0.01 (a CI job runs often).
    correction
        A key of :data:`CORRECTIONS`: ``"sidak"`` (default), ``"bh"``, ``"bonferroni"``.
    test
        ``"auto"``, ``"t"`` or ``"welch"`` (:data:`TESTS`).
    reference_std, reference_n
        The reference's per-pixel standard deviation image (of its
        per-sample estimates, as written by ``ese analyze`` in ``std.exr``)
        and the number of samples it was averaged from; they enable Welch.
        In luminance mode an RGB std is reduced to the upper bound
        ``sum_c w_c q_c`` (conservative); with tiles, pixels are assumed
        independent.
    reference_runs
        Instead: independent renders of the reference (folder, glob, list);
        their mean is the reference and their variance enters Welch exactly.
    tile
        Average each ``K x K`` tile of each render (and reference) first,
        then test tiles: fewer tests, more power against spatially smooth
        bias. ``"auto"`` (default): the smallest size in :data:`AUTO_TILES`
        with at most 1% untestable tiles; ``None``: per pixel.
    screen
        Leave pixels that fail Cochran's rule ``N >= 25 G1^2`` out of the
        per-pixel test (default); ``False`` tests every pixel with variance.
    image_test
        Also test the whole-image mean (see above).
    layer, channels
        What to read from each file.
    color
        ``"luminance"`` (one test per pixel) or ``"rgb"`` (one per pixel and channel).
    save_dir
        When given and the set is biased, write the p-value maps, the
        histogram plot and the JSON verdict there (names prefixed with the
        input's name and a counter, so nothing is overwritten).
    progress
        Show a progress bar while reading.

    Returns
    -------
    CheckResult

    Raises
    ------
    InputError
        Bad arguments, no reference, mismatched sizes, fewer than 2 usable renders.

    References
    ----------
    .. [1] A. Jung, J. Hanika, C. Dachsbacher. Detecting Bias in Monte Carlo
       Renderers using Welch's t-test. JCGT 9(2), 2020.
    .. [2] Z. Šidák. Rectangular confidence regions for the means of
       multivariate normal distributions. JASA 62(318), 1967.
    .. [3] Y. Benjamini, Y. Hochberg. Controlling the false discovery rate.
       JRSS B 57(1), 1995.
    .. [4] R. J. Simes. An improved Bonferroni procedure for multiple tests
       of significance. Biometrika 73(3), 1986.
    .. [5] Mitsuba 3 render tests (``src/render/tests/test_render.py``): a
       z-test with Šidák correction, passing at >= 99.75% of pixels.
    .. [6] D. D. Boos, J. M. Hughes-Oliver. How large does n have to be for
       Z and t intervals? The American Statistician 54(2), 2000.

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
    auto, k, chosen, reference_n = _options(tile, test, reference, reference_std, reference_n, reference_runs)
    channels = tuple(channels) if channels is not None else None
    opts = {"layer": layer, "channels": channels, "color": color}
    also = AUTO_TILES if auto else ()
    s = _read_renders(renders, reference, tile=k, also=also, screen=screen, image_test=image_test, progress=progress, **opts)
    auto = auto and s.moments is not None
    r = _read_reference(s, reference, reference_std, reference_n, reference_runs, chosen, tile=k or 1, also=also if auto else (), **opts)
    if auto:
        k = _auto_tile(s, r, screen)
    kk = k or 1
    if auto or s.moments is not None and kk != 1:
        s.mean, s.var, s.skew = s.moments.at_tile(kk)
    el = _elements(s, r, kk, alpha / (2 if (image_test and s.image_means is not None) else 1), correction, screen)
    img = None
    if image_test and s.image_means is not None:
        img = image_mean_test(s.image_means, r.image_mean, reference_variance=r.image_var, reference_n=r.n if r.image_var is not None else None)
    result = _result(s, r, el, img, alpha=alpha, correction=correction, test=chosen, tile=k)
    if save_dir is not None and not result.passed:
        save_failure(result, save_dir, f"check-{s.label}")
    return result


def _options(tile, test, reference, reference_std, reference_n, reference_runs):
    """Validate the tile and test options; return ``(auto, k, chosen test, reference_n)``."""
    check_choice("test", test, TESTS)
    auto = isinstance(tile, str)
    if auto and tile != "auto":
        raise InputError(f"tile must be a positive integer, 'auto' or None; got {tile!r}")
    k = None if (tile is None or auto) else check_positive_int("tile", tile)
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
    return auto, k, chosen, reference_n


@dataclass(eq=False)
class _Renders:
    """What the read stage gives the test stages (the mean/var/skew of the tile size being tested)."""

    mean: np.ndarray
    var: np.ndarray
    skew: np.ndarray | None
    n: int
    shape: tuple[int, int]
    image_means: np.ndarray | None
    moments: PixelMoments | None
    skipped: tuple
    found_reference: Any
    label: str
    ref_px: np.ndarray | None
    messages: list


def _read_renders(renders, reference, *, tile, also, screen, image_test, progress, layer, channels, color) -> _Renders:
    from ..analysis import Analysis
    from ..analysis.read import read_reference

    if isinstance(renders, Analysis):
        return _from_analysis(renders, tile=tile, screen=screen, image_test=image_test, color=color)
    ref_px = shape0 = None
    if reference is not None:
        ref_px, _ = read_reference(reference, layer=layer, channels=channels)
        shape0 = ref_px.shape[:2]
    pm = pixel_moments(
        renders, shape=shape0, color=color, tile=tile or 1, also_tiles=also, skewness=screen,
        layer=layer, channels=channels, progress=progress,
    )
    messages = [f"skipped {nm}: {why}" for nm, why in pm.skipped]
    return _Renders(pm.mean, pm.variance, pm.skewness, pm.n, pm.shape, pm.image_means, pm, pm.skipped, pm.found_reference, input_label(renders), ref_px, messages)


def _from_analysis(an, *, tile, screen, image_test, color) -> _Renders:
    if tile is not None and tile > 1:
        raise InputError("tiles need the renders themselves; a saved analysis only holds per-pixel mean and std")
    std = scalar_std(an.std_image, color)
    messages = []
    if color == "luminance" and an.mean_image.shape[2] >= 3:
        messages.append("from a saved analysis: luminance std bounded above by sum_c w_c std_c (conservative)")
    if image_test:
        messages.append("from a saved analysis: the whole-image test needs the renders and was not run")
    if screen:
        messages.append("from a saved analysis: no skewness, so pixels are not screened by Cochran's rule")
    return _Renders(to_scalar(an.mean_image, color), std * std, None, an.n, (an.height, an.width), None, None, tuple(an.skipped), None, an.name, None, messages)


def scalar_std(std: np.ndarray, color: str) -> np.ndarray:
    """Std in the colour mode; luminance of RGB std is bounded above by ``sum_c w_c s_c`` (perfectly correlated channels)."""
    if color == "luminance" and std.shape[2] >= 3:
        return (std[:, :, :3] @ LUMINANCE)[:, :, None]
    return to_scalar(std, color)


@dataclass(eq=False)
class _Reference:
    """The reference at the tested resolution: exact image, std image, or reference runs."""

    chosen: str
    image: np.ndarray | None  # scalar reference (None with runs)
    q: np.ndarray | None  # reference std, scalar
    runs: PixelMoments | None
    n: int | None
    image_mean: np.ndarray
    image_var: np.ndarray | None

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Reference mean and (for Welch) variance of its mean at tile size ``k``."""
        if self.runs is not None:
            m, v, _ = self.runs.at_tile(k)
            return m, (v if self.chosen == "welch" else None)
        rv = tile_variance_of_mean(self.q * self.q, k) if (self.q is not None and self.chosen == "welch") else None
        return tile_means(self.image, k), rv


def _read_reference(s: _Renders, reference, reference_std, reference_n, reference_runs, chosen, *, tile, also, layer, channels, color) -> _Reference:
    from ..analysis.read import read_reference

    if reference_runs is not None:
        rm = pixel_moments(reference_runs, shape=s.shape, color=color, tile=tile, also_tiles=also, layer=layer, channels=channels)
        s.messages.extend(f"skipped reference run {nm}: {why}" for nm, why in rm.skipped)
        ivar = rm.image_means.var(axis=0, ddof=1) if chosen == "welch" else None
        return _Reference(chosen, None, None, rm, rm.n, rm.image_means.mean(axis=0), ivar)
    reference = s.found_reference if reference is None else reference
    if reference is None:
        raise InputError("no reference: give one (or reference_runs); none was found beside the renders")
    ref_px = s.ref_px if s.ref_px is not None else read_reference(reference, layer=layer, channels=channels)[0]
    shape = s.shape
    if ref_px.shape[:2] != tuple(shape):
        raise InputError(f"the reference is {ref_px.shape[1]}x{ref_px.shape[0]} but the renders are {shape[1]}x{shape[0]} (width x height)")
    try:
        ref_s = to_scalar(ref_px, color)
    except ValueError as exc:
        raise InputError(f"unusable reference: {exc}") from None
    if ref_s.shape[2] != s.mean.shape[2]:
        raise InputError(f"the reference has {ref_px.shape[2]} channels, the renders {s.mean.shape[2]} in {color} mode")
    q = ivar = None
    if reference_std is not None:
        q = scalar_std(_read_std(reference_std, layer=layer, channels=channels), color)
        if q.shape[:2] != tuple(shape) or q.shape[2] != s.mean.shape[2]:
            raise InputError(f"the reference std image is {q.shape[1]}x{q.shape[0]}x{q.shape[2]}; expected {shape[1]}x{shape[0]}x{s.mean.shape[2]}")
        if chosen == "welch":
            ivar = (q * q).sum(axis=(0, 1)) / float(q.shape[0] * q.shape[1]) ** 2
        else:
            s.messages.append("test='t': the reference's std was given but is ignored (the reference is taken as exact)")
    return _Reference(chosen, ref_s, q, None, reference_n if reference_std is not None else None, ref_s.mean(axis=(0, 1)), ivar)


def _read_std(reference_std: Any, *, layer, channels) -> np.ndarray:
    from ..analysis.read import read_reference

    try:
        px, _ = read_reference(reference_std, layer=layer, channels=channels)
    except InputError as exc:
        raise InputError(str(exc).replace("reference", "reference std", 1)) from None
    if np.any(px < 0):
        raise InputError("the reference std image holds negative values")
    return px


def _testable(n, m, v, g, r, screen):
    equal = ~(v > 0) & equals_reference(m, r)
    ok = t_testable(n, v, g) if screen else np.ones(m.shape, bool)
    return ok | equal


def _auto_tile(s: _Renders, r: _Reference, screen: bool) -> int:
    """The smallest size in :data:`AUTO_TILES` with at most :data:`AUTO_UNTESTABLE_SHARE` untestable tiles."""
    h, w = s.shape
    sizes = [kk for kk in AUTO_TILES if kk == 1 or min(h, w) >= 4 * kk]
    shares = {}
    for kk in sizes:
        m_k, v_k, g_k = s.moments.at_tile(kk)
        shares[kk] = float(1.0 - _testable(s.n, m_k, v_k, g_k, r.at(kk)[0], screen).mean())
        if shares[kk] <= AUTO_UNTESTABLE_SHARE:
            break
    kk = next((x for x in sizes if shares.get(x, 1.0) <= AUTO_UNTESTABLE_SHARE), min(shares, key=lambda x: (shares[x], x)))
    if kk > 1 or shares[kk] > 0:
        s.messages.append(
            f"tile auto: {kk}x{kk} ({shares[kk]:.1%} untestable; per tile size: "
            + ", ".join(f"{x}: {shares[x]:.1%}" for x in shares) + ")"
        )
    return kk


@dataclass(eq=False)
class _Elements:
    t: np.ndarray
    p: np.ndarray
    adj: np.ndarray
    n_tests: int
    p_min: float
    failing: int
    zero: int
    zero_fail: int
    a_level: float
    k: int


def _elements(s: _Renders, r: _Reference, kk: int, a_level: float, correction: str, screen: bool) -> _Elements:
    """Per-element t-tests at tile size ``kk``, corrected over the testable elements."""
    ref_t, ref_var = r.at(kk)
    t, p, zero, equal = t_test(s.mean, s.var, s.n, ref_t, ref_var, r.n if ref_var is not None else None)
    testable = _testable(s.n, s.mean, s.var, s.skew, ref_t, screen)
    p = np.where(testable, p, np.nan)
    adj = np.full(p.shape, np.nan)
    if testable.any():
        adj[testable] = correct(p[testable], correction)
    n_tests = int(testable.sum())
    zero_n, zero_fail = int(zero.sum()), int((zero & ~equal).sum())
    _element_messages(s, kk, zero, equal, testable)
    t = np.where(testable, t, np.nan)  # like p_map: NaN where untestable
    failing = int((np.nan_to_num(adj, nan=1.0) < a_level).sum())
    return _Elements(t, p, adj, n_tests, float(np.nanmin(adj)) if n_tests else 1.0, failing, zero_n, zero_fail, a_level, kk)


def _element_messages(s: _Renders, kk: int, zero, equal, testable) -> None:
    where_word = "tiles" if kk > 1 else "pixels"
    zero_n, zero_fail = int(zero.sum()), int((zero & ~equal).sum())
    if zero_n:
        s.messages.append(f"{zero_n} {where_word} have zero variance across renders (e.g. background); {zero_n - zero_fail} equal the reference (p = 1)")
    if zero_fail:
        idx = np.argwhere(zero & ~equal)[0]
        s.messages.append(
            f"{zero_fail} zero-variance {where_word} differ from the reference, e.g. at (x={idx[1] * kk}, y={idx[0] * kk}): "
            "every render has the same value there, so a t-test cannot judge them (contributions too rare to be sampled, or a real bias); "
            "they are left to the whole-image test (NaN in the p map)"
        )
    skewed = int((~testable & ~zero).sum())
    if skewed:
        s.messages.append(
            f"{skewed} {where_word} are too skewed for a t-test at N = {s.n} (Cochran's rule N >= 25 G1^2 on the skewness' lower bound) and are left to the whole-image test; "
            "render more samples per run, more runs, or use larger tiles"
        )


def _result(s: _Renders, r: _Reference, el: _Elements, img, *, alpha, correction, test, tile) -> CheckResult:
    levels = 2 if img is not None else 1
    p_global = min(1.0, levels * min(el.p_min, img.p_value if img is not None else 1.0))
    passed = bool(p_global >= alpha)
    where = "tiles" if el.k > 1 else "pixels"
    messages = list(s.messages)
    messages.insert(
        0,
        f"{'unbiased' if passed else 'biased'}: {el.failing} of {el.n_tests} {where} fail after {correction} correction "
        f"(smallest corrected p = {el.p_min:.3g}, alpha = {el.a_level:.3g})"
        + (f"; whole-image mean {img.relative_bias:+.3%} vs reference, p = {img.p_value:.3g}" if img is not None else ""),
    )
    if test == "t" and s.n < 10:
        messages.append(f"N = {s.n} renders: the t-test's p-values are rough below ~10 renders")
    if s.moments is not None and s.n >= 3 and not passed and el.failing and el.failing <= 3:
        messages.append("only a few pixels fail: if the renders are firefly-prone, heavy tails make per-pixel t-tests optimistic; render more samples per run")
    return CheckResult(
        statistic=float(np.nanmax(np.abs(el.t))) if el.n_tests else 0.0,
        p_value=float(p_global),
        correction=correction,
        alpha=alpha,
        n_tests=el.n_tests,
        failing_share=el.failing / el.n_tests if el.n_tests else 0.0,
        passed=passed,
        messages=tuple(messages),
        p_map=el.p,
        p_adjusted=el.adj,
        test=test,
        tile=tile,
        n=s.n,
        n_reference=r.n,
        failing=el.failing,
        pixel_p_value=el.p_min,
        raw_failing_share=float((el.p < alpha).mean()) if el.n_tests else 0.0,
        zero_variance=el.zero,
        zero_variance_failing=el.zero_fail,
        image_p_value=None if img is None else img.p_value,
        image_statistic=None if img is None else img.statistic,
        image_bias=None if img is None else img.relative_bias,
        skipped=tuple(s.skipped),
        t_map=el.t,
    )
