"""Per-render spectrum cost of both conventions, ms at s x s (one core, one run).

Run: ``python benchmarks/bench_spectra.py [--size 512] [--repeats 30]``.

Rows, each timed on the same renderer-like ``s x s`` luminance error image:

- ``normalized, streaming``: :func:`ese_toolkit.spectra.streaming_terms`, what
  the analysis kernel runs per render;
- ``paper, streaming``: the same for ``convention="paper"`` (half power, polar
  average as one precomputed operator on the half);
- ``paper, one-shot``: :func:`~ese_toolkit.spectra.power_spectrum` then
  :func:`~ese_toolkit.spectra.radial_average` (full power, ``fftshift``, four
  bilinear gathers), which is what the kernel ran per render before;
- ``authors' recipe``: ``fft2``, ``fftshift``, ``|.|^2`` and the polar
  resampling of ``benchmarks/authors_pipeline.py`` (no file reading).

``first call`` is the first call at this size in the process (the FFT is
already imported; it includes the one-time cached polar grid or operator); ``median`` and ``min`` are over the repeats.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable
from datetime import datetime, timezone

import numpy as np

__all__ = ["main"]


def _time(fn: Callable[[], object], repeats: int) -> tuple[float, float, float]:
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * first, 1e3 * statistics.median(ts), 1e3 * min(ts)


def main() -> None:
    from authors_pipeline import polar_radial_average

    from ese_toolkit.spectra import power_spectrum, radial_average, streaming_terms

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=30)
    a = ap.parse_args()
    s = a.size
    rng = np.random.default_rng(0)
    x = rng.gamma(0.4, 2.0, (s, s, 1)) * (rng.random((s, s, 1)) < 0.7)  # skewed, zero-inflated
    x.flat[rng.integers(x.size, size=3)] += 1e3  # fireflies
    e = x - 0.56
    streaming_terms(e[:8, :8], "normalized")  # import and warm the FFT outside the rows
    rows = {
        "paper, streaming": lambda: streaming_terms(e, "paper"),
        "paper, one-shot": lambda: radial_average(power_spectrum(e, convention="paper"), convention="paper"),
        "authors' recipe": lambda: polar_radial_average(np.abs(np.fft.fftshift(np.fft.fft2(e[:, :, 0]))) ** 2),
        "normalized, streaming": lambda: streaming_terms(e, "normalized"),
    }
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"spectrum per render, {s}x{s}, one core, {platform.machine()} {platform.processor()}, {when}")
    print(f"{'':<24}{'first call ms':>14}{'median ms':>11}{'min ms':>9}")
    med = {}
    for name, fn in rows.items():
        first, med[name], low = _time(fn, a.repeats)
        print(f"{name:<24}{first:>14.2f}{med[name]:>11.2f}{low:>9.2f}")
    new, old, authors, norm = (med[k] for k in rows)  # in the order of the rows
    print(f"paper one-shot / paper streaming: {old / new:.1f}x; authors' recipe / paper streaming: {authors / new:.1f}x; "
          f"paper streaming / normalized streaming: {new / norm:.2f}x")


if __name__ == "__main__":
    main()
