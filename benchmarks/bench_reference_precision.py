"""The reference's own precision and noise, measured: the figures behind ``ese check``'s tolerance (docs/ci.md).

1. float32 running sums of S samples per pixel (as a film accumulates them): the relative error of the mean for
   deterministic pixels (the same value every sample) and noisy ones (exponential samples), against the bounds
   ``(S + 1) u`` (worst case, the default tolerance) and ``sqrt(S) eps32``.
2. What the tolerance costs: power of the gate against a small bias spread over the image, with the reference taken
   as exact (float64) and as float32 of unknown spp (tolerance 9.8e-4).
3. The self-convergence floor of renders at 256 spp against a reference at 4096 spp of the same noise: how often
   it is reported as explained by the reference's noise, unbiased and with a small bias.

Run: ``python benchmarks/bench_reference_precision.py`` (about a minute on one core).
"""

from __future__ import annotations

import numpy as np

from ese_toolkit.gates import check
from ese_toolkit.gates.precision import U32, accumulation_precision
from ese_toolkit.rates import SelfConvergenceAccumulator, bias_message


def float32_sums() -> None:
    rng = np.random.default_rng(0)
    print("| S (spp) | deterministic: median | max | noisy: median | max | (S + 1) u | sqrt(S) eps32 |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for s in (256, 4096, 32000):
        x = rng.uniform(0.05, 5, 2000).astype(np.float32)
        acc = np.zeros_like(x)
        for _ in range(s):
            acc = acc + x
        rel = np.abs((acc / np.float32(s)).astype(np.float64) / x.astype(np.float64) - 1)
        y = rng.exponential(1.0, (s, 300)).astype(np.float32)
        a32 = np.zeros(300, np.float32)
        for k in range(s):
            a32 = a32 + y[k]
        reln = np.abs(a32 / y.astype(np.float64).sum(0) - 1)
        print(f"| {s} | {np.median(rel):.2e} | {rel.max():.2e} | {np.median(reln):.2e} | {reln.max():.2e} | "
              f"{accumulation_precision('float', s):.2e} | {np.sqrt(s) * 2 * U32:.2e} |")


def power(trials: int = 40) -> None:
    print("\n| bias (image-wide) | caught, reference exact | caught, float32 reference (tol 9.8e-4) |")
    print("|---:|---:|---:|")
    ref = np.ones((32, 32))
    for bias in (0.0, 0.005, 0.01):
        rng = np.random.default_rng(7)
        a = b = 0
        for _ in range(trials):
            x = (1 + bias) * ref + rng.normal(0, 0.2, (32, 32, 32))
            a += check(x, ref).verdict == "biased"
            b += check(x, ref.astype(np.float32)).verdict == "biased"
        print(f"| {bias:+.1%} | {a}/{trials} | {b}/{trials} |")


def floor(trials: int = 100) -> None:
    print("\n| N | bias | levels off | explained by the reference's noise |")
    print("|---:|---:|---:|---:|")
    for n in (16, 32):
        for bias in (0.0, 0.005, 0.01):
            expl = lev = 0
            for seed in range(trials):
                rng = np.random.default_rng(seed)
                truth = np.full((64, 64), 2.0)
                acc = SelfConvergenceAccumulator(truth + rng.normal(0, 1 / 64, truth.shape))  # 4096 spp of unit noise
                xs = [(1 + bias) * truth + rng.normal(0, 1 / 16, truth.shape) for _ in range(n)]  # 256 spp
                for x in xs:
                    acc.add(x)
                v = float(np.var(np.array(xs), axis=0, ddof=1).mean())
                sc = acc.result()
                msg = bias_message(sc, reference_noise=v * 256 / 4096, reference_noise_margin=2 * np.sqrt(2 / truth.size))
                expl += "as converged" in msg
                lev += sc.levels_off
            print(f"| {n} | {bias:+.1%} | {lev}/{trials} | {expl}/{trials} |")


if __name__ == "__main__":
    float32_sums()
    power()
    floor()
