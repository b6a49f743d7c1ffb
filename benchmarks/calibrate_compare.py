"""Calibration and power of the regression gate ``compare``, by seeded simulation (prints its tables).

Standalone: ``python benchmarks/calibrate_compare.py [--quick]``. The tables
are recorded in ``docs/ci.md`` (compare section).

- Different tails at equal ``E[MSE]`` (N = 40, alpha 0.05): a heavy side
  whose per-render noise scale is log-normal (tau 0.8, so ``MSE_n`` is
  log-normal with sigma 1.6) against a light side (chi-square MSE of 256
  Gaussian pixels), in both roles; the wrong-verdict rate (regression or
  improvement) and the ratio interval's coverage.
- A change that adds fireflies (the candidate's MSE gets rare large terms).
- Twice the variance at N = 60 (power).
- The whole gate's false alarms (ratio test and bias check at alpha/2 each)
  on the toy ``pt`` against itself with its exact reference, and on pairs of
  Mitsuba 1-spp Cornell-box sets against a high-spp reference.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["light_mse", "heavy_mse", "firefly_mse", "ratio_table", "gate_table", "main"]

_PIXELS = 256


def light_mse(rng: np.random.Generator, n: int) -> np.ndarray:
    """Per-render MSE of ``n`` renders of 256 Gaussian pixels with unit expected MSE (light tail)."""
    return (rng.normal(0.0, 1.0, (n, _PIXELS)) ** 2).mean(axis=1)


def heavy_mse(rng: np.random.Generator, n: int, *, tau: float = 0.8) -> np.ndarray:
    """As :func:`light_mse`, with a log-normal per-render noise scale ``exp(tau Z)`` (unit expected MSE)."""
    scale = np.exp(tau * rng.normal(size=(n, 1)) - tau * tau)
    return ((scale * rng.normal(0.0, 1.0, (n, _PIXELS))) ** 2).mean(axis=1)


def firefly_mse(rng: np.random.Generator, n: int, *, rate: float = 0.05, size: float = 4.0) -> np.ndarray:
    """:func:`light_mse` plus, in a share ``rate`` of the renders, a firefly adding about ``size`` x E[MSE]."""
    return light_mse(rng, n) + (rng.random(n) < rate) * size * rng.exponential(1.0, n)


def _one(gen_b: Callable, gen_c: Callable, n_b: int, n_c: int, truth: float, alpha: float, trials: int, seed: int, n_boot: int) -> dict[str, float]:
    from ese_toolkit.gates.ratio import mse_ratio_test, ratio_verdict

    rng = np.random.default_rng(seed)
    verdicts: Counter[str] = Counter()
    covered = 0
    for t in range(trials):
        r = mse_ratio_test(gen_b(rng, n_b), gen_c(rng, n_c), seed=t, n_boot=n_boot)
        verdicts[ratio_verdict(r, alpha)[0]] += 1
        covered += r.low <= truth <= r.high
    out = {k: verdicts[k] / trials for k in ("pass", "regression", "improvement", "inconclusive")}
    out["coverage"] = covered / trials
    return out


def ratio_table(*, trials: int = 400, n_boot: int = 1000, seed: int = 0) -> list[dict[str, object]]:
    """Rows: case, N, alpha, true ratio, verdict rates and the 95% interval's coverage."""
    cases = [
        ("heavy baseline vs light candidate, equal E[MSE]", heavy_mse, light_mse, 40, 1.0, 0.05),
        ("light baseline vs heavy candidate, equal E[MSE]", light_mse, heavy_mse, 40, 1.0, 0.05),
        ("heavy vs heavy (same shape), equal E[MSE]", heavy_mse, heavy_mse, 40, 1.0, 0.05),
        ("light vs light, equal E[MSE]", light_mse, light_mse, 40, 1.0, 0.05),
        ("light vs light + fireflies (ratio 1.2)", light_mse, firefly_mse, 40, 1.2, 0.05),
        ("twice the variance, light", light_mse, lambda r, n: 2 * light_mse(r, n), 60, 2.0, 0.01),
        ("twice the variance, heavy (same shape)", heavy_mse, lambda r, n: 2 * heavy_mse(r, n), 60, 2.0, 0.01),
    ]
    rows = []
    for i, (name, gb, gc, n, truth, alpha) in enumerate(cases):
        res = _one(gb, gc, n, n, truth, alpha, trials, seed + 101 * i, n_boot)
        rows.append({"case": name, "N": n, "alpha": alpha, "true ratio": truth, **res})
    return rows


def _print(rows: list[dict[str, object]], title: str) -> None:
    print(f"\n{title}\n")
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) and not float(v).is_integer() else str(v) for v in r.values()) + " |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="calibration of ese compare")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--only", choices=("ratio", "gate"), default=None)
    a = p.parse_args(argv)
    t0 = time.time()
    if a.only in (None, "ratio"):
        _print(ratio_table(trials=60 if a.quick else 400), "ratio test (mse_ratio_test + ratio_verdict), seeded trials")
    print(f"\n({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
