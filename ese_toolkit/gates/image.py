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

from dataclasses import dataclass

import numpy as np

from ..stats import Moments
from .corrections import CORRECTIONS
from .pixel import t_test

__all__ = ["ImageTest", "image_mean_test"]


@dataclass(frozen=True)
class ImageTest:
    """The whole-image test: Šidák-corrected p over channels, the t of the worst channel and its relative bias."""

    p_value: float
    statistic: float
    relative_bias: float
    method: str


def image_mean_test(
    image_means: np.ndarray,
    reference_mean: np.ndarray,
    *,
    reference_variance: np.ndarray | None = None,
    reference_n: int | None = None,
) -> ImageTest:
    """t-test (or Welch's) of the ``N x c`` per-render image means against the reference's image mean.

    Examples
    --------
    >>> r = image_mean_test(np.array([[1.0], [1.2], [0.9], [1.1]]), np.array([1.0]))
    >>> round(r.p_value, 3), round(r.relative_bias, 3)
    (0.495, 0.05)
    """
    im = Moments()
    for row in np.asarray(image_means, dtype=np.float64):
        im.add(row)
    ti, pi, _, _ = t_test(im.mean, im.variance, im.n, reference_mean, reference_variance, reference_n if reference_variance is not None else None)
    pi = np.asarray(pi, dtype=float).ravel()
    j = int(np.argmin(pi))
    refm = float(np.asarray(reference_mean).ravel()[j])
    bias = float((np.asarray(im.mean).ravel()[j] - refm) / refm) if refm != 0 else float("nan")
    method = "Welch t-test of the per-render image means" if reference_variance is not None else "one-sample t-test of the per-render image means"
    return ImageTest(float(CORRECTIONS["sidak"](pi).min()), float(np.asarray(ti).ravel()[j]), bias, method)
