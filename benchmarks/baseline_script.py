"""The plain one-process numpy script a user would write instead of ``ese.analyze``.

Run: ``python benchmarks/baseline_script.py REFERENCE.exr RENDER.exr ...``
(prints ``E[MSE]`` and the seconds it took as one JSON line).

Per render: OpenEXR read (separate channels), luminance in float64,
``numpy.fft.rfft2``, a ``bincount`` radial average over precomputed annuli,
and running sums for the per-pixel mean and M2 (Welford). No parallelism, no
cache, no figures: the baseline that ``benchmarks/bench_analyze.py``
compares ``ese.analyze`` with.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import OpenEXR

__all__ = ["luminance", "run"]


def luminance(path: str) -> np.ndarray:
    """Rec. 709 luminance of an RGB EXR, float64."""
    with OpenEXR.File(path, separate_channels=True) as f:
        ch = f.channels()
        r, g, b = (ch[k].pixels for k in ("R", "G", "B"))
    return 0.212671 * r.astype(np.float64) + 0.715160 * g + 0.072169 * b


def run(reference: str, renders: list[str]) -> dict[str, float]:
    """E[MSE], the mean radial average and the per-pixel variance sum of ``renders``."""
    ref = luminance(reference)
    h, w = ref.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    labels = np.minimum(np.rint(np.hypot(fy, fx) * min(h, w)).astype(np.int64), min(h, w) // 2).ravel()
    counts = np.bincount(labels)
    mean = np.zeros((h, w))
    m2 = np.zeros((h, w))
    radial = np.zeros(counts.size)
    mse = []
    for n, p in enumerate(renders, 1):
        e = luminance(p) - ref
        mse.append(float(np.mean(e * e)))
        power = np.abs(np.fft.rfft2(e)) ** 2 / (h * w)
        radial += np.bincount(labels, weights=power.ravel(), minlength=counts.size) / counts
        d = e - mean
        mean += d / n
        m2 += d * (e - mean)
    return {"emse": float(np.mean(mse)), "radial0": float(radial[1] / len(renders)), "var_sum": float(m2.sum() / (len(renders) - 1))}


if __name__ == "__main__":
    t0 = time.perf_counter()
    out = run(sys.argv[1], sys.argv[2:])
    out["seconds"] = time.perf_counter() - t0
    print(json.dumps(out))
