r"""CI gates for renderer changes: a bias test (:func:`check`) and a regression test (:func:`compare`).

Both take sets of short independent renders (folders, globs, lists of paths or
of arrays) and return frozen result objects; the CLI commands ``ese check``
and ``ese compare`` only format them and turn them into exit codes.

The bias gate, :func:`check`
    Per pixel (or per ``K x K`` tile), the renders' mean is tested against the
    reference: Student's one-sample t-test, or Welch's t-test when the
    reference's own variance is known (a standard-deviation image with its
    sample count, or a folder of reference runs) [2]_. The p-values are
    corrected for the number of pixels tested (:data:`CORRECTIONS`: Šidák,
    Benjamini-Hochberg or Bonferroni). A second, always-on test (switch it off
    with ``image_test=False``) tests the whole-image mean: a t-test on the N
    per-render image means, which catches a small bias spread over every
    pixel (e.g. 3% too dark everywhere) that no single pixel can show.

The regression gate, :func:`compare`
    The ratio ``E[MSE]_candidate / E[MSE]_baseline`` (or of ``E[MSE] x mean
    time``, the inverse efficiency, in equal-time mode) with a studentized
    bootstrap interval on the log ratio over the two independent sets, a
    one-sided test of "candidate worse", the Error Spectrum Ensemble bands
    compared band by band in three frequency ranges, and a bias check of the
    candidate when a reference is known.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
.. [2] A. Jung, J. Hanika, C. Dachsbacher. Detecting Bias in Monte Carlo
   Renderers using Welch's t-test. JCGT 9(2), 2020.
.. [3] Z. Šidák. Rectangular confidence regions for the means of multivariate
   normal distributions. JASA 62(318), 1967.
.. [4] Y. Benjamini, Y. Hochberg. Controlling the false discovery rate. JRSS B
   57(1), 1995; R. J. Simes. An improved Bonferroni procedure for multiple
   tests of significance. Biometrika 73(3), 1986.
.. [5] W. Jakob et al. Mitsuba 3 (``src/python/python/chi2.py`` and the render
   regression tests): Šidák-corrected per-pixel tests for CI.
.. [6] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, ch. 12
   (bootstrap-t) and ch. 16 (bootstrap hypothesis tests). Chapman & Hall, 1993.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import check_borders, check_choice, check_positive_int, check_probability
from .color import COLOR_MODES, LUMINANCE, to_scalar
from .errors import EseError, InputError
from ._json import jsonable
from .stats import Moments

__all__ = [
    "CORRECTIONS",
    "TESTS",
    "FREQUENCY_RANGES",
    "PixelMoments",
    "CheckResult",
    "RatioTest",
    "CompareResult",
    "pixel_moments",
    "tile_means",
    "correct",
    "check",
    "mse_ratio_test",
    "compare",
]

# ------------------------------------------------------------------ corrections


def _sidak(p: np.ndarray) -> np.ndarray:
    # 1 - (1 - p)^m, accurate for tiny p.
    m = p.size
    with np.errstate(divide="ignore"):
        return np.clip(-np.expm1(m * np.log1p(-np.minimum(p, 1.0))), 0.0, 1.0)


def _bonferroni(p: np.ndarray) -> np.ndarray:
    return np.minimum(p * p.size, 1.0)


def _bh(p: np.ndarray) -> np.ndarray:
    m = p.size
    order = np.argsort(p, kind="stable")
    scaled = p[order] * m / np.arange(1, m + 1)
    q = np.minimum.accumulate(scaled[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(q, 1.0)
    return out


#: Correction name -> ``f(raw p, flat) -> adjusted p``. A test rejects where the
#: adjusted p is below alpha; the smallest adjusted p is the global p-value.
CORRECTIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sidak": _sidak,
    "bh": _bh,
    "bonferroni": _bonferroni,
}
_CORRECTION_NAMES = {
    "sidak": "Šidák (familywise error rate; exact for independent pixels)",
    "bh": "Benjamini-Hochberg (false discovery rate; global test = Simes)",
    "bonferroni": "Bonferroni (familywise error rate; any dependence)",
}

#: Test name -> description; ``"auto"`` picks ``welch`` when the reference's variance is given.
TESTS: dict[str, str] = {
    "auto": "Welch's t-test when the reference's variance is given, else the one-sample t-test",
    "t": "one-sample Student t-test of the renders' mean against the reference (reference exact)",
    "welch": "Welch's unequal-variance t-test (reference with its own variance and sample count)",
}


def correct(p: np.ndarray, method: str = "sidak") -> np.ndarray:
    """Adjust the p-values ``p`` (any shape) for testing them all at once.

    Parameters
    ----------
    p
        Raw p-values in [0, 1].
    method
        A key of :data:`CORRECTIONS`.

    Returns
    -------
    numpy.ndarray
        Adjusted p-values, same shape; reject where they are below alpha.

    Examples
    --------
    >>> correct(np.array([0.01, 0.04, 0.5]), "bonferroni").tolist()
    [0.03, 0.12, 1.0]
    >>> correct(np.array([0.01, 0.04, 0.5]), "sidak").round(4).tolist()
    [0.0297, 0.1153, 0.875]
    >>> correct(np.array([0.01, 0.04, 0.5]), "bh").round(3).tolist()
    [0.03, 0.06, 0.5]
    """
    check_choice("correction", method, CORRECTIONS)
    a = np.asarray(p, dtype=np.float64)
    if a.size == 0:
        return a.copy()
    return CORRECTIONS[method](a.ravel()).reshape(a.shape)


# ---------------------------------------------------------------- pixel moments


def _tile_sums(a: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums over ``k x k`` tiles of ``H x W x c`` and the pixel count of each tile (edges hold fewer)."""
    h, w = a.shape[:2]
    rows, cols = np.arange(0, h, k), np.arange(0, w, k)
    s = np.add.reduceat(np.add.reduceat(a, rows, axis=0), cols, axis=1)
    return s, np.minimum(k, h - rows)[:, None] * np.minimum(k, w - cols)[None, :]


def tile_means(x: np.ndarray, k: int) -> np.ndarray:
    """Average ``H x W x c`` over ``k x k`` tiles; edge tiles average the pixels they have.

    Examples
    --------
    >>> tile_means(np.arange(9.0).reshape(3, 3, 1), 2)[:, :, 0].tolist()
    [[2.0, 3.5], [6.5, 8.0]]
    """
    a = np.asarray(x, dtype=np.float64)
    if k == 1:
        return a
    s, cnt = _tile_sums(a, k)
    return s / cnt[:, :, None]


def _tile_variance_of_mean(var: np.ndarray, k: int) -> np.ndarray:
    """Variance of a tile mean from per-pixel variances, assuming independent pixels."""
    if k == 1:
        return var
    s, cnt = _tile_sums(var, k)
    return s / (cnt * cnt)[:, :, None]


@dataclass(frozen=True, eq=False)
class PixelMoments:
    """Per-pixel (or per-tile) mean and variance of a render set, from one streaming pass.

    ``mean``/``variance`` are ``H' x W' x c`` (``H' = ceil(H / tile)``; ``c``
    is 1 for luminance, 3 for RGB), ``image_means`` is ``N x c`` (each
    render's whole-image mean), ``shape`` the untiled ``(H, W)``.
    """

    n: int
    mean: np.ndarray
    variance: np.ndarray
    image_means: np.ndarray
    shape: tuple[int, int]
    tile: int
    color: str
    names: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]
    time_s: np.ndarray
    spp: np.ndarray
    found_reference: Path | None = None
    source: dict[str, Any] = field(default_factory=dict)
    skewness: np.ndarray | None = None
    by_tile: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def at_tile(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(mean, variance, skewness)`` at tile size ``k`` (one of those accumulated)."""
        if k == self.tile:
            return self.mean, self.variance, self.skewness
        if k not in self.by_tile:
            raise ValueError(f"tile size {k} was not accumulated; have {sorted({self.tile, *self.by_tile})}")
        return self.by_tile[k]


def pixel_moments(
    renders: Any,
    *,
    shape: tuple[int, int] | None = None,
    color: str = "luminance",
    tile: int | None = None,
    also_tiles: Sequence[int] = (),
    skewness: bool = False,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    progress: Any = False,
) -> PixelMoments:
    """Stream a render set once into per-pixel moments (renders are never all in memory).

    Files are read with the reader path of :func:`ese_toolkit.analysis.analyze`
    (the same skip reasons: unreadable, wrong size, NaN/Inf samples).

    Parameters
    ----------
    renders
        A folder, glob, list of paths, ``N x H x W (x C)`` array or list of arrays.
    shape
        Expected ``(H, W)``; default: the first readable render's.
    color
        ``"luminance"`` or ``"rgb"``.
    tile
        Average each ``tile x tile`` block of each render first (``None``: 1).
    also_tiles
        More tile sizes to accumulate in the same pass (see :meth:`PixelMoments.at_tile`).
    skewness
        Also accumulate the third central moment (for the sample skewness).
    layer, channels
        What to read from each file.
    progress
        Show a progress bar.

    Raises
    ------
    InputError
        Fewer than 2 usable renders.

    Examples
    --------
    >>> pm = pixel_moments(np.ones((3, 4, 6)), tile=2)
    >>> pm.n, pm.mean.shape, float(pm.variance.max())
    (3, (2, 3, 1), 0.0)
    """
    from ._progress import progress_callback
    from .analysis.read import Skip, first_reasons, items_and_reference, load_item, validate_pixels

    check_choice("color", color, COLOR_MODES)
    k = 1 if tile is None else check_positive_int("tile", tile)
    channels = tuple(channels) if channels is not None else None
    items, found_ref, info = items_and_reference(renders, None)
    sizes = [k] + [check_positive_int("tile", t) for t in also_tiles if t != k]
    accs = {kk: Moments(third=skewness) for kk in dict.fromkeys(sizes)}
    pix, img = accs[k], Moments()
    names: list[str] = []
    times: list[float] = []
    spps: list[float] = []
    means: list[np.ndarray] = []
    skipped: dict[int, tuple[str, str]] = {}
    n_ch = None
    advance, close = progress_callback(progress, len(items), "reading renders")
    try:
        for it in items:
            try:
                px, t, s = load_item(it, layer=layer, channels=channels)
                if shape is None:
                    shape = px.shape[:2]
                validate_pixels(px, tuple(shape), None)
                y = to_scalar(px, color)
                if n_ch is None:
                    n_ch = y.shape[2]
                elif y.shape[2] != n_ch:
                    raise Skip(f"wrong channel count: {px.shape[2]}")
            except Skip as exc:
                skipped[it.index] = (it.name, str(exc))
            except ValueError as exc:  # luminance of a 2-channel image
                skipped[it.index] = (it.name, str(exc))
            else:
                for kk, acc in accs.items():
                    acc.add(tile_means(y, kk))
                m = y.mean(axis=(0, 1))
                img.add(m)
                means.append(m)
                names.append(it.name)
                times.append(np.nan if t is None else float(t))
                spps.append(np.nan if s is None else float(s))
            if advance:
                advance(1)
    finally:
        close()
    if pix.n < 2:
        raise InputError(f"need at least 2 usable renders; got {pix.n} of {len(items)}" + first_reasons(skipped))
    return PixelMoments(
        n=pix.n,
        mean=pix.mean,
        variance=pix.variance,
        image_means=np.vstack(means),
        shape=(int(shape[0]), int(shape[1])),
        tile=k,
        color=color,
        names=tuple(names),
        skipped=tuple(skipped[i] for i in sorted(skipped)),
        time_s=np.asarray(times),
        spp=np.asarray(spps),
        found_reference=found_ref,
        source=info,
        skewness=pix.skewness if skewness else None,
        by_tile={kk: (a.mean, a.variance, a.skewness if skewness else None) for kk, a in accs.items() if kk != k},
    )


#: Tile sizes ``tile="auto"`` chooses from, smallest first.
AUTO_TILES = (1, 2, 4, 8, 16)
#: Largest share of untestable elements ``tile="auto"`` accepts.
AUTO_UNTESTABLE_SHARE = 0.01
#: Cochran's rule is applied to ``|G1| - SKEW_MARGIN * SE(G1)``.
SKEW_MARGIN = 2.0


def _skew_se(n: int) -> float:
    """Standard error of the sample skewness G1 of ``n`` normal samples."""
    return math.sqrt(6.0 * n * (n - 1) / ((n - 2) * (n + 1) * (n + 3)))


def t_testable(n: int, variance: np.ndarray, skewness: np.ndarray | None) -> np.ndarray:
    """Where a t-test on ``n`` samples can be trusted: variance > 0 and Cochran's rule.

    Monte Carlo pixel estimates are skewed (rare bright paths), and the t-test
    of a skewed mean is optimistic until ``n`` is large against the skewness
    ``G1``: the rule of thumb ``n >= 25 G1^2`` (Cochran 1977; Boos and
    Hughes-Oliver 2000) is where the one-sided error stays near nominal. The
    sample skewness is itself noisy at small ``n`` (standard error about
    ``sqrt(6 / n)`` for normal data), so the rule is applied to
    ``|G1| - SE(G1)`` (:data:`SKEW_MARGIN`): a pixel is only set aside when it is clearly
    skewed, not when Gaussian noise happens to look skewed.

    Examples
    --------
    >>> t_testable(30, np.array([1.0, 1.0, 1.0, 0.0]), np.array([0.5, 1.5, 3.0, np.nan])).tolist()
    [True, True, False, False]
    """
    ok = np.asarray(variance) > 0
    if skewness is not None and n > 3:
        g = np.abs(np.nan_to_num(np.asarray(skewness), nan=0.0))
        lower = np.maximum(g - SKEW_MARGIN * _skew_se(n), 0.0)
        ok &= n >= 25.0 * lower * lower
    return ok


# ------------------------------------------------------------------------ check


@dataclass(frozen=True, eq=False)
class CheckResult:
    """The bias test's verdict (:func:`check`).

    Attributes
    ----------
    statistic
        The largest ``|t|`` over the tested pixels (or tiles).
    p_value
        Global p-value of "the renders are unbiased": the smallest corrected
        per-pixel p-value, combined by Bonferroni with the whole-image test's
        p-value when that runs (``min(1, 2 min(p_pixels, p_image))``).
    correction, alpha, test, tile
        How it was tested.
    n_tests
        Pixels (or tiles) times channels tested.
    failing, failing_share
        Count and share of tests rejected after correction (at the alpha of
        the pixel level).
    passed
        ``p_value >= alpha``: no pixel fails after correction and the
        whole-image mean agrees with the reference's.
    messages
        What a reader needs to know (skipped renders, zero-variance pixels, ...).
    p_map, p_adjusted
        Raw and corrected p-values, ``H' x W' x c``.
    """

    statistic: float
    p_value: float
    correction: str
    alpha: float
    n_tests: int
    failing_share: float
    passed: bool
    messages: tuple[str, ...]
    p_map: np.ndarray
    p_adjusted: np.ndarray
    test: str
    tile: int | None
    n: int
    n_reference: int | None
    failing: int
    pixel_p_value: float
    raw_failing_share: float
    zero_variance: int
    zero_variance_failing: int
    image_p_value: float | None
    image_statistic: float | None
    image_bias: float | None
    skipped: tuple[tuple[str, str], ...] = ()
    t_map: np.ndarray | None = None

    @property
    def verdict(self) -> str:
        """``"unbiased"`` or ``"biased"``."""
        return "unbiased" if self.passed else "biased"

    def to_dict(self) -> dict[str, Any]:
        """The JSON verdict (no arrays)."""
        return jsonable(
            {
                "verdict": self.verdict,
                "passed": self.passed,
                "test": self.test,
                "test_description": TESTS[self.test],
                "statistic": self.statistic,
                "statistic_description": "max |t| over the tested pixels" + (" (tiles)" if self.tile else ""),
                "p_value": self.p_value,
                "alpha": self.alpha,
                "correction": self.correction,
                "correction_description": _CORRECTION_NAMES[self.correction],
                "rule": _RULE,
                "n_renders": self.n,
                "n_reference": self.n_reference,
                "tile": self.tile,
                "n_tests": self.n_tests,
                "failing": self.failing,
                "failing_share": self.failing_share,
                "raw_failing_share": self.raw_failing_share,
                "pixel_p_value": self.pixel_p_value,
                "image_test": None
                if self.image_p_value is None
                else {"p_value": self.image_p_value, "t": self.image_statistic, "relative_bias": self.image_bias},
                "zero_variance": {"pixels": self.zero_variance, "failing": self.zero_variance_failing},
                "skipped": [{"file": f, "reason": r} for f, r in self.skipped],
                "messages": list(self.messages),
            }
        )

    def save(self, out_dir: str | PathLike, *, prefix: str = "") -> dict[str, Path]:
        """Write ``{prefix}p_map.exr`` (raw p; ``p_adjusted.exr`` too), ``{prefix}p_hist.png`` and ``{prefix}verdict.json``."""
        from .io import write_exr

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "p_map": out / f"{prefix}p_map.exr",
            "p_adjusted": out / f"{prefix}p_adjusted.exr",
            "plot": out / f"{prefix}p_hist.png",
            "verdict": out / f"{prefix}verdict.json",
        }
        write_exr(paths["p_map"], self.p_map)
        write_exr(paths["p_adjusted"], self.p_adjusted)
        _plot_check(self, paths["plot"])
        paths["verdict"].write_text(json.dumps(self.to_dict(), indent=2, ensure_ascii=False) + "\n")
        return paths


_RULE = (
    "biased when the smallest corrected per-pixel p-value, or the whole-image test's p-value, "
    "is below alpha/L (L = 2 levels with the whole-image test, else 1)"
)


def _t_test(mean, var, n, ref, ref_var=None, ref_n=None):
    """t, df and two-sided p per element; zero-variance elements are decided exactly.

    (Johnson's 1978 skewness-corrected t was tried for skewed pixels: it
    added the noise of the sample skewness to t and broke the calibration on
    Gaussian data at N = 20, so skewed pixels are screened out instead.)
    """
    from scipy import stats

    v1 = var / n
    if ref_var is None:
        se2 = v1
        df = np.full(np.shape(mean), float(n - 1))
    else:
        v2 = ref_var / ref_n
        se2 = v1 + v2
        with np.errstate(divide="ignore", invalid="ignore"):
            df = se2 * se2 / (v1 * v1 / (n - 1) + v2 * v2 / (ref_n - 1))
        df = np.where(np.isfinite(df), df, float(min(n, ref_n) - 1))
    diff = mean - ref
    zero = ~(se2 > 0)
    equal = zero & (np.abs(diff) <= 1e-6 * np.maximum(np.abs(mean), np.abs(ref)))
    num = diff
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / np.sqrt(se2)
    t = np.where(zero, np.where(equal, 0.0, np.copysign(np.inf, diff)), t)
    p = np.where(zero, np.where(equal, 1.0, 0.0), 2.0 * stats.t.sf(np.abs(t), np.maximum(df, 1.0)))
    return t, p, zero, equal


def _read_std(reference_std: Any, *, layer, channels) -> np.ndarray:
    from .analysis.read import read_reference

    try:
        px, _ = read_reference(reference_std, layer=layer, channels=channels)
    except InputError as exc:
        raise InputError(str(exc).replace("reference", "reference std", 1)) from None
    if np.any(px < 0):
        raise InputError("the reference std image holds negative values")
    return px


def _scalar_std(std: np.ndarray, color: str) -> np.ndarray:
    """Std in the colour mode; luminance of RGB std is bounded above by sum w_i s_i (perfectly correlated channels)."""
    if color == "luminance" and std.shape[2] >= 3:
        return (std[:, :, :3] @ LUMINANCE)[:, :, None]
    return to_scalar(std, color)


def _unique_prefix(out: Path, stem: str) -> str:
    i = 0
    while True:
        pre = f"{stem}-{i:03d}_" if i else f"{stem}_"
        if not any(out.glob(f"{pre}*")):
            return pre
        i += 1


def _save_failure(result: Any, save_dir: str | PathLike, stem: str) -> None:
    """Save a failed test's data and plot in ``save_dir``, under a prefix no earlier file uses."""
    out = Path(save_dir)
    out.mkdir(parents=True, exist_ok=True)
    result.save(out, prefix=_unique_prefix(out, stem))


def _label(x: Any) -> str:
    from .io.discovery import is_pathlike

    if is_pathlike(x):
        name = Path(str(x)).name
        return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "renders"
    return "arrays"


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
    from .analysis import Analysis
    from .analysis.read import read_reference

    alpha = check_probability("alpha", alpha)
    check_choice("correction", correction, CORRECTIONS)
    check_choice("test", test, TESTS)
    check_choice("color", color, COLOR_MODES)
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
    channels = tuple(channels) if channels is not None else None
    messages: list[str] = []
    ref_px = None
    k0 = k or 1
    also = AUTO_TILES if auto else ()

    # The renders -------------------------------------------------------------
    if isinstance(renders, Analysis):
        if k is not None and k > 1:
            raise InputError("tiles need the renders themselves; a saved analysis only holds per-pixel mean and std")
        auto, also = False, ()
        mean = to_scalar(renders.mean_image, color)
        std = _scalar_std(renders.std_image, color)
        n = renders.n
        pm = None
        var = std * std
        skew = None
        image_means = None
        shape = (renders.height, renders.width)
        skipped = tuple(renders.skipped)
        if color == "luminance" and renders.mean_image.shape[2] >= 3:
            messages.append("from a saved analysis: luminance std bounded above by sum_c w_c std_c (conservative)")
        if image_test:
            messages.append("from a saved analysis: the whole-image test needs the renders and was not run")
        if screen:
            messages.append("from a saved analysis: no skewness, so pixels are not screened by Cochran's rule")
        found_ref = None
        label = renders.name
    else:
        shape0 = None
        if reference is not None:
            ref_px, _ = read_reference(reference, layer=layer, channels=channels)
            shape0 = ref_px.shape[:2]
        pm = pixel_moments(
            renders, shape=shape0, color=color, tile=k0, also_tiles=also, skewness=screen,
            layer=layer, channels=channels, progress=progress,
        )
        mean, var, n, image_means, shape = pm.mean, pm.variance, pm.n, pm.image_means, pm.shape
        skew = pm.skewness
        skipped = pm.skipped
        found_ref = pm.found_reference
        label = _label(renders)
        for nm, why in skipped:
            messages.append(f"skipped {nm}: {why}")

    # The reference ------------------------------------------------------------
    ref_n = None
    ref_img_mean = ref_img_var = None
    rm = ref_s = q = None
    if reference_runs is not None:
        rm = pixel_moments(reference_runs, shape=shape, color=color, tile=k0, also_tiles=also, layer=layer, channels=channels)
        ref_n = rm.n
        ref_img_mean = rm.image_means.mean(axis=0)
        ref_img_var = rm.image_means.var(axis=0, ddof=1) if chosen == "welch" else None
        for nm, why in rm.skipped:
            messages.append(f"skipped reference run {nm}: {why}")
    else:
        if reference is None:
            reference = found_ref
        if reference is None:
            raise InputError("no reference: give one (or reference_runs); none was found beside the renders")
        if ref_px is None:
            ref_px, _ = read_reference(reference, layer=layer, channels=channels)
        if ref_px.shape[:2] != tuple(shape):
            raise InputError(f"the reference is {ref_px.shape[1]}x{ref_px.shape[0]} but the renders are {shape[1]}x{shape[0]} (width x height)")
        try:
            ref_s = to_scalar(ref_px, color)
        except ValueError as exc:
            raise InputError(f"unusable reference: {exc}") from None
        if ref_s.shape[2] != mean.shape[2]:
            raise InputError(f"the reference has {ref_px.shape[2]} channels, the renders {mean.shape[2]} in {color} mode")
        ref_img_mean = ref_s.mean(axis=(0, 1))
        if reference_std is not None:
            q = _scalar_std(_read_std(reference_std, layer=layer, channels=channels), color)
            if q.shape[:2] != tuple(shape) or q.shape[2] != mean.shape[2]:
                raise InputError(f"the reference std image is {q.shape[1]}x{q.shape[0]}x{q.shape[2]}; expected {shape[1]}x{shape[0]}x{mean.shape[2]}")
            ref_n = reference_n
            if chosen == "welch":
                ref_img_var = (q * q).sum(axis=(0, 1)) / float(q.shape[0] * q.shape[1]) ** 2
            if chosen == "t":
                messages.append("test='t': the reference's std was given but is ignored (the reference is taken as exact)")

    def _ref_at(kk: int) -> tuple[np.ndarray, np.ndarray | None]:
        if rm is not None:
            m, v, _ = rm.at_tile(kk)
            return m, (v if chosen == "welch" else None)
        rv = _tile_variance_of_mean(q * q, kk) if (q is not None and chosen == "welch") else None
        return tile_means(ref_s, kk), rv

    def _testable(kk: int, m: np.ndarray, v: np.ndarray, g: np.ndarray | None, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        equal = ~(v > 0) & (np.abs(m - r) <= 1e-6 * np.maximum(np.abs(m), np.abs(r)))
        ok = t_testable(n, v, g if screen else None) if screen else np.ones(m.shape, bool)
        return ok | equal, equal

    # The tile size ----------------------------------------------------------------
    if auto:
        h, w = shape
        sizes = [kk for kk in AUTO_TILES if kk == 1 or min(h, w) >= 4 * kk]
        shares = {}
        for kk in sizes:
            m_k, v_k, g_k = pm.at_tile(kk)
            ok_k, _ = _testable(kk, m_k, v_k, g_k, _ref_at(kk)[0])
            shares[kk] = float(1.0 - ok_k.mean())
            if shares[kk] <= AUTO_UNTESTABLE_SHARE:
                break
        kk = next((x for x in sizes if shares.get(x, 1.0) <= AUTO_UNTESTABLE_SHARE), min(shares, key=lambda x: (shares[x], x)))
        mean, var, skew = pm.at_tile(kk)
        if kk > 1 or shares[kk] > 0:
            messages.append(
                f"tile auto: {kk}x{kk} ({shares[kk]:.1%} untestable; per tile size: "
                + ", ".join(f"{x}: {shares[x]:.1%}" for x in shares) + ")"
            )
        k = kk
    kk = k or 1
    ref_t, ref_var = _ref_at(kk)

    # Pixel level -------------------------------------------------------------
    t, p, zero, equal = _t_test(mean, var, n, ref_t, ref_var, ref_n if ref_var is not None else None)
    testable, _ = _testable(kk, mean, var, skew, ref_t)
    p = np.where(testable, p, np.nan)
    levels = 2 if (image_test and image_means is not None) else 1
    a_level = alpha / levels
    adj = np.full(p.shape, np.nan)
    if testable.any():
        adj[testable] = correct(p[testable], correction)
    rejected = np.nan_to_num(adj, nan=1.0) < a_level
    n_tests = int(testable.sum())
    p_pix = float(np.nanmin(adj)) if n_tests else 1.0
    zero_n = int(zero.sum())
    zero_fail = int((zero & ~equal).sum())
    where_word = "tiles" if kk > 1 else "pixels"
    if zero_n:
        messages.append(f"{zero_n} {where_word} have zero variance across renders (e.g. background); {zero_n - zero_fail} equal the reference (p = 1)")
    if zero_fail:
        idx = np.argwhere(zero & ~equal)[0]
        messages.append(
            f"{zero_fail} zero-variance {where_word} differ from the reference, e.g. at (x={idx[1] * kk}, y={idx[0] * kk}): "
            "every render has the same value there, so a t-test cannot judge them (contributions too rare to be sampled, or a real bias); "
            "they are left to the whole-image test (NaN in the p map)"
        )
    skewed = int((~testable & ~zero).sum())
    if skewed:
        messages.append(
            f"{skewed} {where_word} are too skewed for a t-test at N = {n} (Cochran's rule N >= 25 G1^2 on the skewness' lower bound) and are left to the whole-image test; "
            "render more samples per run, more runs, or use larger tiles"
        )
    t = np.where(testable, t, np.nan)  # like p_map: NaN where untestable
    stat = float(np.nanmax(np.abs(t))) if n_tests else 0.0

    # Whole-image level -----------------------------------------------------------
    p_img = t_img = bias_img = None
    if levels == 2:
        im = Moments()
        for row in image_means:
            im.add(row)
        ti, pi, _, _ = _t_test(im.mean, im.variance, n, ref_img_mean, ref_img_var, ref_n if ref_img_var is not None else None)
        pi_adj = _sidak(np.asarray(pi, dtype=float).ravel())
        j = int(np.argmin(pi))
        p_img, t_img = float(pi_adj.min()), float(np.asarray(ti).ravel()[j])
        refm = float(np.asarray(ref_img_mean).ravel()[j])
        bias_img = float((np.asarray(im.mean).ravel()[j] - refm) / refm) if refm != 0 else float("nan")
    p_global = min(1.0, levels * min(p_pix, p_img if p_img is not None else 1.0))
    passed = bool(p_global >= alpha)
    failing = int(rejected.sum())
    where = "tiles" if kk > 1 else "pixels"
    messages.insert(
        0,
        f"{'unbiased' if passed else 'biased'}: {failing} of {n_tests} {where} fail after {correction} correction "
        f"(smallest corrected p = {p_pix:.3g}, alpha = {a_level:.3g})"
        + (f"; whole-image mean {bias_img:+.3%} vs reference, p = {p_img:.3g}" if p_img is not None else ""),
    )
    if chosen == "t" and n < 10:
        messages.append(f"N = {n} renders: the t-test's p-values are rough below ~10 renders")
    if pm is not None and n >= 3 and not passed and failing and failing <= 3:
        messages.append("only a few pixels fail: if the renders are firefly-prone, heavy tails make per-pixel t-tests optimistic; render more samples per run")
    result = CheckResult(
        statistic=stat,
        p_value=float(p_global),
        correction=correction,
        alpha=alpha,
        n_tests=n_tests,
        failing_share=failing / n_tests if n_tests else 0.0,
        passed=passed,
        messages=tuple(messages),
        p_map=p,
        p_adjusted=adj,
        test=chosen,
        tile=k,
        n=n,
        n_reference=ref_n,
        failing=failing,
        pixel_p_value=p_pix,
        raw_failing_share=float((p < alpha).mean()) if n_tests else 0.0,
        zero_variance=zero_n,
        zero_variance_failing=zero_fail,
        image_p_value=p_img,
        image_statistic=t_img,
        image_bias=bias_img,
        skipped=tuple(skipped),
        t_map=t,
    )
    if save_dir is not None and not passed:
        _save_failure(result, save_dir, f"check-{label}")
    return result


def _plot_check(result: CheckResult, path: Path) -> None:
    import matplotlib

    from .plots import _figure

    fig = _figure(10, 4)
    ax1, ax2 = fig.subplots(1, 2)
    p = result.p_map.ravel()
    p = p[np.isfinite(p)]  # untestable pixels are NaN
    bins = 40
    ax1.hist(p, bins=bins, range=(0, 1), color="#4477aa", edgecolor="white")
    ax1.axhline(p.size / bins, color="k", ls="--", lw=1, label="uniform (unbiased)")
    ax1.set_xlabel("per-pixel p-value (uncorrected)")
    ax1.set_ylabel("count")
    ax1.set_title(f"{result.verdict}: {result.failing} of {result.n_tests} fail ({result.correction})")
    ax1.legend(loc="upper right")
    with np.errstate(divide="ignore"):
        lp = -np.log10(np.maximum(result.p_map.min(axis=2), 1e-300))
    cmap = matplotlib.colormaps["magma"].with_extremes(bad="#bbbbbb")
    im = ax2.imshow(np.ma.masked_invalid(lp), cmap=cmap, interpolation="nearest")
    ax2.set_title("-log10 p (min over channels)" + (f", {result.tile}x{result.tile} tiles" if result.tile else "") + "; grey: untestable", fontsize=9)
    ax2.set_xticks([])
    ax2.set_yticks([])
    fig.colorbar(im, ax=ax2, shrink=0.8)
    fig.savefig(path, dpi=100)


# ---------------------------------------------------------------------- compare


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


_N_BOOT = 4000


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
    n_boot: int = _N_BOOT,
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


#: Frequency range name -> (lo, hi) in cycles per pixel: thirds of the Nyquist
#: range 0..0.5; ``high`` includes the diagonal corner frequencies above 0.5.
FREQUENCY_RANGES: dict[str, tuple[float, float]] = {
    "low": (0.0, 1.0 / 6.0),
    "mid": (1.0 / 6.0, 1.0 / 3.0),
    "high": (1.0 / 3.0, math.inf),
}


@dataclass(frozen=True, eq=False)
class CompareResult:
    """The regression gate's verdict (:func:`compare`).

    ``ratio``, ``low``, ``high``: ``E_candidate / E_baseline`` with its
    ``confidence`` interval (``E`` = expected MSE, or expected MSE x mean
    render time when ``equal_time``); ``p_value``: one-sided p of "candidate
    worse"; ``verdict``: ``"regression"`` (``p_value < alpha``),
    ``"improvement"`` (``p_better < alpha``) or ``"pass"``; ``bands``: the
    band-by-band table; ``bias``: the candidate's :class:`CheckResult` or
    ``None``; ``failed``: what the exit code acts on (regression or biased).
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

    @property
    def failed(self) -> bool:
        """True for a regression or a biased candidate (the CI exit code 1)."""
        return self.verdict == "regression" or (self.bias is not None and not self.bias.passed)

    def worse_bands(self) -> list[str]:
        """``"band/range"`` labels whose interval lies wholly above 1."""
        b = self.bands
        return [f"{r.band}/{r.range}" for r in b.itertuples() if r.worse]

    def better_bands(self) -> list[str]:
        b = self.bands
        return [f"{r.band}/{r.range}" for r in b.itertuples() if r.better]

    def to_dict(self) -> dict[str, Any]:
        """The JSON verdict."""
        return jsonable(
            {
                "verdict": self.verdict,
                "gate": "fail" if self.failed else "pass",
                "metric": self.metric,
                "equal_time": self.equal_time,
                "ratio": self.ratio,
                "low": self.low,
                "high": self.high,
                "confidence": self.confidence,
                "p_value": self.p_value,
                "p_better": self.p_better,
                "alpha": self.alpha,
                "test": "one-sided: candidate worse (ratio > 1); " + self.method,
                "baseline": {"value": self.baseline, "n": self.n_baseline},
                "candidate": {"value": self.candidate, "n": self.n_candidate},
                "worse_bands": self.worse_bands(),
                "better_bands": self.better_bands(),
                "bands": self.bands.to_dict(orient="records"),
                "bias": None if self.bias is None else self.bias.to_dict(),
                "messages": list(self.messages),
            }
        )

    def save(self, out_dir: str | PathLike, *, prefix: str = "") -> dict[str, Path]:
        """Write ``{prefix}compare.json``, ``{prefix}bands.csv`` and ``{prefix}compare.png``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"verdict": out / f"{prefix}compare.json", "bands": out / f"{prefix}bands.csv", "plot": out / f"{prefix}compare.png"}
        paths["verdict"].write_text(json.dumps(self.to_dict(), indent=2, ensure_ascii=False) + "\n")
        self.bands.to_csv(paths["bands"], index=False)
        _plot_compare(self, paths["plot"])
        if self.bias is not None and not self.bias.passed:
            paths.update({f"bias_{k}": v for k, v in self.bias.save(out, prefix=f"{prefix}bias_").items()})
        return paths


def _is_saved(x: Any) -> bool:
    from .io.discovery import is_pathlike

    return is_pathlike(x) and (Path(str(x)) / "summary.json").is_file() and (Path(str(x)) / "radial.npz").is_file()


def _as_analysis(x: Any, reference: Any, *, role: str, color, layer, channels, workers, messages: list[str]):
    """An Analysis with raw (not time-normalised) MSE and radial, and whether renders are at hand."""
    from .analysis import Analysis, SkipWarning, analyze, load

    if isinstance(x, Analysis):
        an, renders = x, False
    elif _is_saved(x):
        an, renders = load(x), False
    else:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SkipWarning)
            try:
                an = analyze(x, reference, time_normalize=False, color=color, layer=layer, channels=channels, workers=workers, examples=False)
            except InputError as exc:
                raise InputError(f"{role}: {exc}") from None
        for w in caught:
            if issubclass(w.category, SkipWarning):
                messages.append(f"{role}: {w.message}")
        renders = True
    scale = float(an.options.get("time_scale") or 1.0) if an.options.get("time_normalized") else 1.0
    return an, renders, scale


def _band_values(radial: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """N x 3: mean radial power in the low, mid and high ranges of :data:`FREQUENCY_RANGES`."""
    cols = []
    for lo, hi in FREQUENCY_RANGES.values():
        sel = (freqs >= lo) & (freqs < hi)
        cols.append(radial[:, sel].mean(axis=1) if sel.any() else np.full(radial.shape[0], np.nan))
    return np.stack(cols, axis=1)


def _band_boot(mse: np.ndarray, v: np.ndarray, borders, rng: np.random.Generator, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Band x range values (point, and ``b`` bootstrap replicates re-sorting each resample by MSE)."""
    from .ensemble import _floor_pct, band_edges, band_indices

    n = mse.size
    edges = [(_floor_pct(lo, n), _floor_pct(hi, n)) for lo, hi in band_edges(borders)]
    point = np.array([v[i].mean(axis=0) if i.size else np.full(v.shape[1], np.nan) for i in band_indices(mse, borders=borders)] + [v.mean(axis=0)])
    reps = np.empty((b, len(edges) + 1, v.shape[1]))
    step = max(1, 1_000_000 // (n * v.shape[1]))
    for s in range(0, b, step):
        e = min(b, s + step)
        idx = rng.integers(0, n, size=(e - s, n))
        order = np.argsort(mse[idx], axis=1, kind="stable")
        sv = v[np.take_along_axis(idx, order, axis=1)]  # (r, n, 3)
        for j, (a0, a1) in enumerate(edges):
            reps[s:e, j] = sv[:, a0:a1].mean(axis=1) if a1 > a0 else np.nan
        reps[s:e, -1] = sv.mean(axis=1)
    return point, reps


def _bands_table(an_b, an_c, scale_b: float, scale_c: float, tmul_b: float, tmul_c: float, *, confidence: float, seed: int, n_boot: int):
    import pandas as pd

    from .ensemble import band_edges, band_label

    fb, fc = np.asarray(an_b.frequencies), np.asarray(an_c.frequencies)
    if fb.shape != fc.shape or not np.allclose(fb, fc):
        raise InputError("baseline and candidate have different spectrum frequencies (image size or convention differ)")
    borders = tuple(an_b.options.get("borders") or (10, 20, 50, 80, 90))
    borders = check_borders(borders)
    vb = _band_values(np.asarray(an_b.radial) / scale_b * tmul_b, fb)
    vc = _band_values(np.asarray(an_c.radial) / scale_c * tmul_c, fc)
    rng = np.random.default_rng(seed + 1)
    pb, rb = _band_boot(np.asarray(an_b.mse), vb, borders, rng, n_boot)
    pc, rc = _band_boot(np.asarray(an_c.mse), vc, borders, rng, n_boot)
    a = (1 - confidence) / 2
    labels = [band_label(lo, hi) for lo, hi in band_edges(borders)] + ["mean"]
    rows = []
    with np.errstate(divide="ignore", invalid="ignore"):
        lr = np.log(rc) - np.log(rb)
        for j, lab in enumerate(labels):
            for r, (name, (flo, fhi)) in enumerate(FREQUENCY_RANGES.items()):
                x = lr[:, j, r]
                x = x[np.isfinite(x)]
                ratio = pc[j, r] / pb[j, r] if pb[j, r] > 0 else np.nan
                lo, hi = (np.exp(np.quantile(x, [a, 1 - a])) if x.size > 10 else (np.nan, np.nan))
                rows.append(
                    {
                        "band": lab,
                        "range": name,
                        "f_lo": flo,
                        "f_hi": fhi if math.isfinite(fhi) else float(fb.max()),
                        "baseline": pb[j, r],
                        "candidate": pc[j, r],
                        "ratio": ratio,
                        "low": float(lo),
                        "high": float(hi),
                        "worse": bool(lo > 1),
                        "better": bool(hi < 1),
                    }
                )
    return pd.DataFrame(rows)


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
    workers: int | None = None,
    n_boot: int = _N_BOOT,
    save_dir: str | PathLike | None = None,
) -> CompareResult:
    """Is the candidate renderer worse than the baseline? (the regression gate).

    Each side is a render folder (analysed here against ``reference``), a
    folder saved by ``ese analyze --out`` (read with
    :func:`ese_toolkit.analysis.load`, so a baseline is analysed once and
    reused) or an :class:`~ese_toolkit.analysis.Analysis`.

    - The metric ``E`` is the expected MSE ``mean_n MSE_n``; in equal-time
      mode ``E[MSE] x mean render time`` (the inverse efficiency, so a
      renderer that is twice as noisy but four times as fast passes).
    - :func:`mse_ratio_test` gives ``E_c / E_b`` with a ``confidence``
      interval and the one-sided p-value of "candidate worse".
    - Verdict: ``"regression"`` when that p-value is below ``alpha``,
      ``"improvement"`` when the reverse one-sided p-value is, else ``"pass"``.
      The default ``alpha = 0.01`` keeps false alarms to one CI run in a
      hundred for an unchanged renderer.
    - The ESE bands (renders sorted by MSE, percentile bands [1]_) are
      compared band by band in three frequency ranges
      (:data:`FREQUENCY_RANGES`): the ratio of mean radial power with a
      percentile-bootstrap interval that re-sorts each resample; a
      band/range is ``worse`` when its interval lies above 1. These are
      descriptive (uncorrected), they say where the change is, not whether
      it counts.
    - With a reference (given, or found beside the candidate's renders) the
      candidate is also checked for bias with :func:`check` at ``alpha``.

    Parameters
    ----------
    baseline, candidate
        Render folders, saved analysis folders, or Analysis objects.
    reference
        Reference image used to analyse render folders and for the bias
        check. Without one, a render folder's own ``reference.exr`` is used,
        else the mean of its renders (then MSE is variance only and bias is
        invisible; the messages say so).
    alpha
        Level of the one-sided test (and of the bias check).
    equal_time
        Compare ``E[MSE] x mean time``. ``None``: when both sets know every
        render's time.
    confidence
        Coverage of the ratio's and the bands' intervals.
    seed
        Bootstrap seed (results are reproducible).
    color, layer, channels, workers
        Passed to :func:`ese_toolkit.analysis.analyze` for render folders.
    n_boot
        Bootstrap replicates.
    save_dir
        When given and the gate fails, write the JSON verdict, the band
        table and a plot there (names prefixed with the candidate's name and
        a counter).

    Returns
    -------
    CompareResult

    References
    ----------
    .. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error
       of Light Transport Algorithms. CGF 38(4), EGSR 2019.

    Examples
    --------
    >>> from ese_toolkit.analysis import analyze
    >>> rng = np.random.default_rng(0)
    >>> ref = np.ones((16, 16))
    >>> base = analyze(ref + rng.normal(0, 0.1, (30, 16, 16)), ref, workers=1, examples=False)
    >>> cand = analyze(ref + rng.normal(0, 0.2, (30, 16, 16)), ref, workers=1, examples=False)
    >>> r = compare(base, cand, n_boot=1000)
    >>> r.verdict, round(r.ratio, 1)
    ('regression', 4.0)
    """
    alpha = check_probability("alpha", alpha)
    confidence = check_probability("confidence", confidence)
    check_choice("color", color, COLOR_MODES)
    if equal_time is not None and not isinstance(equal_time, (bool, np.bool_)):
        raise InputError(f"equal_time must be True, False or None; got {equal_time!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an integer; got {seed!r}")
    channels = tuple(channels) if channels is not None else None
    messages: list[str] = []
    opts = {"color": color, "layer": layer, "channels": channels, "workers": workers, "messages": messages}
    an_b, _, scale_b = _as_analysis(baseline, reference, role="baseline", **opts)
    an_c, cand_renders, scale_c = _as_analysis(candidate, reference, role="candidate", **opts)
    if (an_b.width, an_b.height) != (an_c.width, an_c.height):
        raise InputError(f"baseline is {an_b.width}x{an_b.height} but candidate is {an_c.width}x{an_c.height}")
    for key in ("convention", "color", "relative"):
        vb, vc = an_b.options.get(key), an_c.options.get(key)
        if vb != vc:
            raise InputError(f"baseline and candidate were analysed with different {key}: {vb!r} vs {vc!r}")
    rl_b = an_b.options.get("reference") == "mean of the renders"
    rl_c = an_c.options.get("reference") == "mean of the renders"
    if rl_b != rl_c:
        messages.append("one set's MSE is against a reference, the other's against the mean of its own renders: the ratio mixes MSE with variance")
    elif rl_b:
        messages.append("no reference: each set's MSE is against the mean of its own renders (variance only; bias is invisible)")

    mb = np.asarray(an_b.mse) / scale_b
    mc = np.asarray(an_c.mse) / scale_c
    tb, tc = np.asarray(an_b.time_s, dtype=float), np.asarray(an_c.time_s, dtype=float)
    known_b = tb.size == mb.size and bool(np.all(np.isfinite(tb)) and np.all(tb > 0))
    known_c = tc.size == mc.size and bool(np.all(np.isfinite(tc)) and np.all(tc > 0))
    if equal_time is None:
        equal_time = known_b and known_c
        if equal_time:
            messages.append(f"equal-time comparison (automatic: both sets know their render times): metric E[MSE] x mean time; mean times {tb.mean():.4g} s vs {tc.mean():.4g} s")
        else:
            which = " and ".join(nm for nm, k in (("baseline", known_b), ("candidate", known_c)) if not k)
            messages.append(f"equal-sample comparison: render times unknown for the {which} (equal-time needs both)")
    elif equal_time:
        if not (known_b and known_c):
            which = " and ".join(nm for nm, k in (("baseline", known_b), ("candidate", known_c)) if not k)
            raise InputError(f"equal_time needs every render's time; unknown for the {which}")
        messages.append(f"equal-time comparison: metric E[MSE] x mean time; mean times {tb.mean():.4g} s vs {tc.mean():.4g} s")
    else:
        messages.append("equal-sample comparison (equal_time off): metric E[MSE]")
    equal_time = bool(equal_time)
    rt = mse_ratio_test(mb, mc, baseline_time=tb if equal_time else None, candidate_time=tc if equal_time else None, confidence=confidence, seed=seed, n_boot=n_boot)
    if rt.p_worse < alpha:
        verdict = "regression"
    elif rt.p_better < alpha:
        verdict = "improvement"
    else:
        verdict = "pass"
    bands = _bands_table(
        an_b, an_c, scale_b, scale_c, tb.mean() if equal_time else 1.0, tc.mean() if equal_time else 1.0, confidence=confidence, seed=seed, n_boot=n_boot
    )
    metric = "E[MSE] x mean time" if equal_time else "E[MSE]"
    messages.insert(
        0,
        f"{verdict}: {metric} ratio candidate/baseline = {rt.ratio:.4g}, {confidence:.0%} interval [{rt.low:.4g}, {rt.high:.4g}], "
        f"one-sided p(worse) = {rt.p_worse:.3g} at alpha = {alpha:g}",
    )
    worse = [f"{r.band}/{r.range}" for r in bands.itertuples() if r.worse and r.band != "mean"]
    if worse:
        messages.append("worse in (percentile band/frequency range): " + ", ".join(worse))
    for nm, n in (("baseline", rt.n_baseline), ("candidate", rt.n_candidate)):
        if n < 20:
            messages.append(f"the {nm} has only {n} renders: the bootstrap interval is rough below ~20")

    # Bias of the candidate ---------------------------------------------------------
    bias = None
    ref = reference
    if ref is None and cand_renders:
        from .io.discovery import discover_renders, is_pathlike

        if is_pathlike(candidate):
            try:
                ref = discover_renders(candidate).reference
            except EseError:
                ref = None
    if ref is None and not cand_renders:
        label = an_c.options.get("reference")
        if label and label not in ("mean of the renders", "array") and Path(str(label)).is_file():
            ref = label
    if ref is not None:
        src = candidate if cand_renders else an_c
        bias = check(src, ref, alpha=alpha, color=color, layer=layer, channels=channels)
        messages.append(("candidate unbiased" if bias.passed else "candidate BIASED") + f" against the reference (bias check: p = {bias.p_value:.3g}, {bias.failing} pixels fail)")
    else:
        messages.append("no reference known: the candidate was not checked for bias")
    result = CompareResult(
        ratio=rt.ratio,
        low=rt.low,
        high=rt.high,
        p_value=rt.p_worse,
        verdict=verdict,
        bands=bands,
        bias=bias,
        messages=tuple(messages),
        p_better=rt.p_better,
        alpha=alpha,
        confidence=confidence,
        equal_time=equal_time,
        method=rt.method,
        baseline=rt.baseline,
        candidate=rt.candidate,
        n_baseline=rt.n_baseline,
        n_candidate=rt.n_candidate,
        metric=metric,
        baseline_mse=mb * (tb.mean() if equal_time else 1.0),
        candidate_mse=mc * (tc.mean() if equal_time else 1.0),
    )
    if save_dir is not None and result.failed:
        _save_failure(result, save_dir, f"compare-{_label(candidate) if not hasattr(candidate, 'name') else _label(candidate.name)}")
    return result


def _plot_compare(result: CompareResult, path: Path) -> None:
    from .plots import _figure

    fig = _figure(11, 4)
    ax1, ax2 = fig.subplots(1, 2)
    data = [d for d in (result.baseline_mse, result.candidate_mse) if d is not None]
    if len(data) == 2:
        ax1.boxplot(data, showmeans=True)
        ax1.set_xticks([1, 2], ["baseline", "candidate"])
        ax1.set_yscale("log")
        ax1.set_ylabel("MSE per render" + (" x mean time" if result.equal_time else ""))
    ax1.set_title(f"{result.verdict}: ratio {result.ratio:.3g} [{result.low:.3g}, {result.high:.3g}]")
    b = result.bands
    labels = list(dict.fromkeys(b["band"]))
    x = np.arange(len(labels))
    for r, (name, color) in enumerate(zip(FREQUENCY_RANGES, ("#4477aa", "#228833", "#ee6677"))):
        sub = b[b["range"] == name].set_index("band").loc[labels]
        y = sub["ratio"].to_numpy(dtype=float)
        err = np.vstack([y - sub["low"].to_numpy(dtype=float), sub["high"].to_numpy(dtype=float) - y])
        ax2.errorbar(x + (r - 1) * 0.2, y, yerr=np.abs(err), fmt="o", color=color, label=f"{name} frequencies", capsize=3)
    ax2.axhline(1, color="k", lw=1, ls="--")
    ax2.set_yscale("log")
    ax2.set_xticks(x, labels)
    ax2.set_xlabel("ESE band (MSE percentiles)")
    ax2.set_ylabel("power ratio candidate / baseline")
    ax2.legend(fontsize=8)
    fig.savefig(path, dpi=100)
