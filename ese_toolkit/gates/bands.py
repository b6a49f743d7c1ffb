"""The Error Spectrum Ensemble bands of two render sets compared band by band (:func:`bands_table`).

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import check_borders
from ..errors import InputError
from ..spectra import FREQUENCY_RANGES

__all__ = ["FREQUENCY_RANGES", "bands_table"]




def _band_values(radial: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """N x 3: mean radial power in the low, mid and high ranges of :data:`FREQUENCY_RANGES`."""
    cols = []
    for lo, hi in FREQUENCY_RANGES.values():
        sel = (freqs >= lo) & (freqs < hi)
        cols.append(radial[:, sel].mean(axis=1) if sel.any() else np.full(radial.shape[0], np.nan))
    return np.stack(cols, axis=1)


def _band_boot(mse: np.ndarray, v: np.ndarray, borders, rng: np.random.Generator, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Band x range values (point, and ``b`` bootstrap replicates re-sorting each resample by MSE)."""
    from ..ensemble import band_indices

    n = mse.size
    sizes = [i.size for i in band_indices(np.arange(n, dtype=np.float64), borders=borders)]
    stops = np.cumsum(sizes)
    edges = [(int(b - s), int(b)) for s, b in zip(sizes, stops)]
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


def bands_table(an_b, an_c, scale_b: float, scale_c: float, tmul_b: float, tmul_c: float, *, confidence: float, seed: int, n_boot: int):
    """The band-by-band table of :func:`ese_toolkit.gates.compare`: ESE band x frequency range power ratios.

    For each percentile band of the renders sorted by MSE (and the mean over
    all), the ratio candidate/baseline of mean radial power in each of
    :data:`FREQUENCY_RANGES`, with a percentile-bootstrap interval whose
    resamples are re-sorted by MSE; ``worse``/``better``: the interval lies
    wholly above/below 1. Descriptive (uncorrected): where a change is.
    """
    import pandas as pd

    from ..ensemble import band_edges, band_label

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
