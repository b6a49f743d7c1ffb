"""Whole-image tests of :func:`~ese_toolkit.gates.check`: the N per-render image means against the reference's.

Per-pixel tests are weak against a small bias spread over the whole image;
the mean over all pixels of each render is one number per independent render,
so a test on those N numbers is not affected by correlation between pixels.

References
----------
.. [1] A. Jung, J. Hanika, C. Dachsbacher. Detecting Bias in Monte Carlo
   Renderers using Welch's t-test. JCGT 9(2), 2020.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..stats import Moments
from .corrections import CORRECTIONS
from .pixel import t_test
from .screen import PixelCumulants, renders_needed, shrink, skew_testable, z_for

__all__ = ["ImageTest", "image_mean_skewness", "image_mean_test"]


@dataclass(frozen=True)
class ImageTest:
    """The whole-image test: Šidák-corrected p over channels, the t of the worst channel and its relative bias.

    ``skewness`` is the screened skewness of the image mean (worst channel),
    ``testable`` whether it passes the screen at the test's z (or the
    rejection is in the skewness' conservative tail: a right-skewed mean
    found too high), ``renders_needed`` how many renders would pass it.
    """

    p_value: float
    statistic: float
    relative_bias: float
    method: str
    skewness: float = float("nan")
    testable: bool = True
    renders_needed: int | None = None


def image_mean_skewness(image_means: np.ndarray, variance: np.ndarray, skewness: np.ndarray, *, pixels: PixelCumulants | None = None) -> np.ndarray:
    """Per channel, the larger of the N image means' own sample skewness (less twice its standard error) and the pixels' pooled one (less
    twice its standard error for normal pixels of equal variance).

    For independent pixels the image mean's third cumulant and variance are
    sums over pixels, so its skewness is ``sum_p k3_p / (sum_p var_p)^1.5``
    with ``k3_p = G1_p s_p^3``: pooled over every pixel, it sees the tail
    that a few rare bright paths put into the image mean even when the N
    image means happened to miss it. ``pixels``: those ``k3_p`` and
    variances already computed for the tile levels (:class:`~.screen.PixelCumulants`
    of ``variance`` and ``skewness``; the same bits).

    Examples
    --------
    >>> means = np.linspace(1.0, 1.1, 30)[:, None]  # symmetric: own skewness 0
    >>> round(float(image_mean_skewness(means, np.ones((4, 4, 1)), np.full((4, 4, 1), 4.0))[0]), 3)
    0.776
    """
    x = np.asarray(image_means, dtype=np.float64)
    n = x.shape[0]
    d = x - x.mean(axis=0)
    m2, m3 = (d**2).mean(axis=0), (d**3).mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        own = np.where(m2 > 0, m3 / m2**1.5 * np.sqrt(n * (n - 1)) / max(n - 2, 1), 0.0)
        own = shrink(own, 2.0 * math.sqrt(6.0 * n * (n - 1) / ((n - 2) * (n + 1) * (n + 3)))) if n > 2 else own * 0.0
        pixels = pixels if pixels is not None else PixelCumulants(variance, skewness)
        v, k3 = pixels.variance, pixels.k3
        pooled = k3.sum(axis=(0, 1)) / v.sum(axis=(0, 1)) ** 1.5
        npix = np.maximum((v > 0).sum(axis=(0, 1)), 1)
    pooled = shrink(np.nan_to_num(pooled), 2.0 * np.sqrt(6.0 / (n * npix)))
    return np.where(np.abs(own) >= np.abs(pooled), own, pooled)


def image_mean_test(
    image_means: np.ndarray,
    reference_mean: np.ndarray,
    *,
    reference_variance: np.ndarray | None = None,
    reference_n: int | None = None,
    skewness: np.ndarray | None = None,
    alpha: float = 0.01,
    tolerance: np.ndarray | float | None = None,
) -> ImageTest:
    """t-test (or Welch's) of the ``N x c`` per-render image means against the reference's image mean.

    With ``skewness`` (per channel, e.g. :func:`image_mean_skewness`) the
    test is screened at the z of ``alpha`` (:mod:`ese_toolkit.gates.screen`).
    ``tolerance`` (per channel): the reference's precision, by which the
    difference is shrunk first (:func:`~ese_toolkit.gates.precision.shrink_difference`).

    Examples
    --------
    >>> r = image_mean_test(np.array([[1.0], [1.2], [0.9], [1.1]]), np.array([1.0]))
    >>> round(r.p_value, 3), round(r.relative_bias, 3)
    (0.495, 0.05)
    """
    im = Moments()
    for row in np.asarray(image_means, dtype=np.float64):
        im.add(row)
    ti, pi, _, _ = t_test(im.mean, im.variance, im.n, reference_mean, reference_variance, reference_n if reference_variance is not None else None, tolerance)
    pi = np.asarray(pi, dtype=float).ravel()
    j = int(np.argmin(pi))
    refm = float(np.asarray(reference_mean).ravel()[j])
    bias = float((np.asarray(im.mean).ravel()[j] - refm) / refm) if refm != 0 else float("nan")
    method = "Welch t-test of the per-render image means" if reference_variance is not None else "one-sample t-test of the per-render image means"
    p, t = float(CORRECTIONS["sidak"](pi).min()), float(np.asarray(ti).ravel()[j])
    if skewness is None:
        return ImageTest(p, t, bias, method)
    g = np.asarray(skewness, dtype=np.float64).ravel()
    z = z_for(alpha, g.size)
    gj = float(g[j])
    ok = bool(np.all(skew_testable(g, im.n, z)))
    conservative = p < alpha and gj * t > 0  # a right-skewed mean found too high (or left-skewed too low)
    gmax = float(g[np.argmax(np.abs(g))])
    need = None if ok else renders_needed(gmax, z)
    return ImageTest(p, t, bias, method + ", screened by pooled skewness", gmax, ok or conservative, need)
