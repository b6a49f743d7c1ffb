"""What the authors' published pipeline does per file, re-implemented for timing.

Run: ``python benchmarks/authors_pipeline.py RENDER.exr ...`` (one JSON line:
``E[MSE]`` in their convention and the seconds it took).

Celarek et al. (EGSR 2019) publish a Python pipeline (``descriptor_comp.comp``
in their repository, ``python/compute_descriptors``). This is our own code
doing the same work per file, so ``benchmarks/bench_analyze.py`` can compare
with it on the same folder and reader:

1. a first read of every file (RGB, float64), summing the mean image;
2. the reference is the luminance of that mean (no external reference);
3. a second read of every file, its luminance, the error ``e``;
4. ``e^2`` summed per pixel; a full complex float64 ``fft2`` of ``e``,
   ``fftshift``, ``|.|^2``; bilinear resampling on a polar grid of
   ``4 s`` angles and radii ``0..floor((s-1)/2)`` in numpy, averaged over
   angles; the MSE.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import OpenEXR

__all__ = ["read_rgb", "polar_radial_average", "run"]

_Y = np.array([0.212671, 0.715160, 0.072169])


def read_rgb(path: str) -> np.ndarray:
    """``H x W x 3`` float64 RGB of an EXR."""
    with OpenEXR.File(path, separate_channels=True) as f:
        ch = f.channels()
        return np.stack([ch[k].pixels for k in ("R", "G", "B")], axis=-1).astype(np.float64)


def polar_radial_average(p: np.ndarray) -> np.ndarray:
    """Mean over ``4 s`` angles of ``p`` sampled bilinearly on a polar grid about its centre."""
    s = min(p.shape)
    r0, c0 = (p.shape[0] - s) // 2, (p.shape[1] - s) // 2
    sq = p[r0 : r0 + s, c0 : c0 + s]
    radii = np.arange((s - 1) // 2 + 1)
    angles = np.arange(4 * s) * (2 * np.pi / (4 * s))
    rr, aa = np.meshgrid(radii, angles)
    y = rr * np.sin(aa) + s / 2
    x = rr * np.cos(aa) + s / 2
    y0 = np.clip(np.floor(y).astype(int), 0, s - 1)
    x0 = np.clip(np.floor(x).astype(int), 0, s - 1)
    y1, x1 = np.minimum(y0 + 1, s - 1), np.minimum(x0 + 1, s - 1)
    ty, tx = y - np.floor(y), x - np.floor(x)
    v = sq[y0, x0] * (1 - ty) * (1 - tx) + sq[y0, x1] * (1 - ty) * tx + sq[y1, x0] * ty * (1 - tx) + sq[y1, x1] * ty * tx
    return v.mean(axis=0)


def run(paths: list[str]) -> dict[str, float]:
    """The authors' per-file work on ``paths``; returns E[MSE] and the first radial bin."""
    mean = None
    for p in paths:  # first read: the mean image
        img = read_rgb(p)
        mean = img if mean is None else mean + img
    ref = (mean / len(paths)) @ _Y
    var = np.zeros_like(ref)
    mse, radial = [], []
    for p in paths:  # second read: errors
        e = read_rgb(p) @ _Y - ref
        var += e * e
        spec = np.abs(np.fft.fftshift(np.fft.fft2(e))) ** 2
        radial.append(polar_radial_average(spec))
        mse.append(float(np.mean(e * e)))
    return {"emse": float(np.mean(mse)), "radial1": float(np.mean([r[1] for r in radial]))}


if __name__ == "__main__":
    t0 = time.perf_counter()
    out = run(sys.argv[1:])
    out["seconds"] = time.perf_counter() - t0
    print(json.dumps(out))
