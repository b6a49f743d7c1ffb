"""Coverage of the bias² interval (ese_toolkit.analysis.bias) over seeded trials; prints a markdown table.

Run: python benchmarks/bench_bias_split.py [--trials 200]

Each trial draws N error images of 16 x 16 pixels with mean ``mu`` (the
bias) and unit variance: Gaussian, standardised lognormal (skewness 6.2), or
Gaussian shared by 2 x 2 pixel blocks (spatially correlated); the table is
the share of 95% intervals holding the true ``mu²``. The figures are in
docs/method.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from ese_toolkit.analysis.bias import bias_variance


def _errors(rng: np.random.Generator, n: int, mu: float, noise: str) -> np.ndarray:
    if noise == "gaussian":
        return rng.normal(mu, 1.0, size=(n, 16, 16))
    if noise == "lognormal":
        x = rng.lognormal(0.0, 1.0, size=(n, 16, 16))
        return (x - np.exp(0.5)) / np.sqrt((np.e - 1.0) * np.e) + mu
    z = rng.normal(0.0, 1.0, size=(n, 8, 8))
    return np.repeat(np.repeat(z, 2, axis=1), 2, axis=2) + mu


def covered(e: np.ndarray, mu: float) -> bool:
    n = len(e)
    pairs = np.array([(i, i + 1) for i in range(n - 1)])
    d = np.square(e[1:] - e[:-1]).reshape(n - 1, -1).sum(axis=1)
    mse = np.square(e).reshape(n, -1).mean(axis=1)
    s2 = e.var(axis=0, ddof=1)
    b2, _ = bias_variance(mse.mean(), s2.sum(), e[0].size, n=n, mse=mse, pair_index=pairs, pair_sq_diff=d,
                          bias_noise_sum=float(np.sum((e.mean(axis=0) ** 2 - s2 / n) * s2)))
    return bool(b2.low <= mu * mu <= b2.high)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"| noise | N | bias | coverage of the 95% interval ({args.trials} trials, 16 x 16 pixels) |")
    print("|---|---|---|---|")
    for noise in ("gaussian", "lognormal", "2x2 blocks"):
        for n in (10, 40):
            for mu in (0.0, 0.1):
                c = np.mean([covered(_errors(rng, n, mu, noise), mu) for _ in range(args.trials)])
                print(f"| {noise} | {n} | {mu} | {c:.3f} |")


if __name__ == "__main__":
    main()
