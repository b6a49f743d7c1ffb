"""Multiple-testing corrections for the per-element tests of :func:`~ese_toolkit.gates.check`.

References
----------
.. [1] Z. Šidák. Rectangular confidence regions for the means of multivariate
   normal distributions. JASA 62(318), 1967.
.. [2] Y. Benjamini, Y. Hochberg. Controlling the false discovery rate. JRSS B
   57(1), 1995; R. J. Simes. An improved Bonferroni procedure for multiple
   tests of significance. Biometrika 73(3), 1986.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validate import check_choice

__all__ = ["CORRECTIONS", "CORRECTION_NAMES", "correct"]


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
CORRECTION_NAMES = {
    "sidak": "Šidák (familywise error rate; exact for independent pixels)",
    "bh": "Benjamini-Hochberg (false discovery rate; global test = Simes)",
    "bonferroni": "Bonferroni (familywise error rate; any dependence)",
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
