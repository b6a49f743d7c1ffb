"""Time the toy integrator's C kernels: ms per 256x256 image at 1 spp, one core.

Run: ``python benchmarks/bench_toy.py [--size 256] [--spp 1] [--repeats 30]``.
The kernels are single threaded; the target is <= 20 ms for pt and is.
Also times :func:`ese_toolkit.render.toy.reference` and
:func:`ese_toolkit.experiments.error_expectation` at its defaults.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

__all__ = ["main"]


def _time(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts), 1e3 * min(ts)


def main() -> None:
    from ese_toolkit.experiments import error_expectation
    from ese_toolkit.render.toy import ALGORITHMS, reference, render

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=30)
    a = ap.parse_args()
    print(f"toy integrator, {a.size}x{a.size}, {a.spp} spp, one core, {platform.processor() or platform.machine()}")
    print(f"{'algorithm':<12}{'median ms':>12}{'min ms':>10}{'ns/sample':>12}")
    n = a.size * a.size * a.spp
    for name in ALGORITHMS:
        seeds = iter(range(10**9))
        med, best = _time(lambda: render(name, width=a.size, height=a.size, spp=a.spp, seed=next(seeds)), a.repeats)
        print(f"{name:<12}{med:>12.2f}{best:>10.2f}{1e6 * med / n:>12.1f}")
    med, best = _time(lambda: reference(a.size, a.size), a.repeats)
    print(f"{'reference':<12}{med:>12.2f}{best:>10.2f}{'':>12}")
    med, best = _time(error_expectation, 2)
    print(f"{'error_expectation(n_max=1e7)':<28} {med / 1e3:.2f} s")


if __name__ == "__main__":
    main()
