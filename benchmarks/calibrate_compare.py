"""Calibration and power of the regression gate ``compare``, by seeded simulation (prints its tables).

Standalone: ``python benchmarks/calibrate_compare.py [--quick] [--only ratio|timing|gate]``. The tables
are recorded in ``docs/ci.md`` (compare section).

- Different tails at equal ``E[MSE]`` (N = 40, alpha 0.05): a heavy side
  whose per-render noise scale is log-normal (tau 0.8, so ``MSE_n`` is
  log-normal with sigma 1.6) against a light side (chi-square MSE of 256
  Gaussian pixels), in both roles; the wrong-verdict rate (regression or
  improvement) and the ratio interval's coverage.
- A change that adds fireflies (the candidate's MSE gets rare large terms).
- Twice the variance at N = 60 (power).
- Timing (``--only timing``, issue 21), through
  :func:`ese_toolkit.gates.timing.ratio_gate` (the mode and ratio stage
  ``compare`` runs): unbiased pairs at equal spp whose times come from two
  runs (means 0.17 s and 0.25 s, 40% spread), in both orders, with the
  default mode and with equal time forced (the old default); 4 against 16
  spp with times proportional to spp (equal time by default); a renderer
  twice as slow at equal noise, equal time forced.
- The whole gate's false alarms (ratio test and bias check at alpha/2 each)
  on the toy ``pt`` against itself with its exact reference, and on pairs of
  Mitsuba 1-spp Cornell-box sets against a high-spp reference.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["light_mse", "heavy_mse", "firefly_mse", "ratio_table", "timing_table", "gate_table", "main"]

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


def ratio_table(*, trials: int = 1000, n_boot: int = 1000, seed: int = 0) -> list[dict[str, object]]:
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


def _times(rng: np.random.Generator, n: int, mean: float, cv: float = 0.4) -> np.ndarray:
    """``n`` render times: gamma with mean ``mean`` and coefficient of variation ``cv``."""
    k = 1.0 / (cv * cv)
    return rng.gamma(k, mean / k, n)


def _timing_case(spp_b: float, spp_c: float, t_b: float, t_c: float, equal_time: bool | None, n: int, alpha: float, trials: int, seed: int,
                 n_boot: int) -> dict[str, float]:
    """``trials`` seeded pairs through ``ratio_gate``: per-render MSE ``light_mse / spp``, times around ``t_b``, ``t_c`` (40% spread)."""
    from ese_toolkit.gates.timing import ratio_gate

    rng = np.random.default_rng(seed)
    c: Counter[str] = Counter()
    for t in range(trials):
        mb, mc = light_mse(rng, n) / spp_b, light_mse(rng, n) / spp_c
        g = ratio_gate(mb, mc, baseline_time=_times(rng, n, t_b), candidate_time=_times(rng, n, t_c), baseline_spp=np.full(n, spp_b),
                       candidate_spp=np.full(n, spp_c), equal_time=equal_time, alpha=alpha, seed=t, n_boot=n_boot)
        c[g.verdict] += 1
        c["equal time"] += g.equal_time
        c["timing warned"] += any("two runs" in w or "differs" in w for w in g.warnings)
    return {k: c[k] / trials for k in ("equal time", "pass", "regression", "improvement", "inconclusive", "timing warned")}


def timing_table(*, trials: int = 200, n_boot: int = 1000, seed: int = 7) -> list[dict[str, object]]:
    """Rows: case, mode asked, N, alpha, the true ratio of the metric, the share decided in equal time, verdict rates, and timing warnings."""
    cases = [
        ("equal spp (4), times from two runs 0.17 s / 0.25 s", 4, 4, 0.17, 0.25, None, 1.0),
        ("equal spp (4), times from two runs 0.25 s / 0.17 s", 4, 4, 0.25, 0.17, None, 1.0),
        ("the same, equal time forced (the old default)", 4, 4, 0.17, 0.25, True, 1.0),
        ("4 vs 16 spp, times proportional to spp", 4, 16, 0.17, 0.68, None, 1.0),
        ("16 vs 4 spp, times proportional to spp", 16, 4, 0.68, 0.17, None, 1.0),
        ("2x slower at equal noise (4 spp), equal time", 4, 4, 0.17, 0.34, True, 2.0),
    ]
    rows = []
    for i, (name, sb, sc, tb, tc, et, truth) in enumerate(cases):
        res = _timing_case(sb, sc, tb, tc, et, 40, 0.01, trials, seed + 37 * i, n_boot)
        rows.append({"case": name, "mode": {None: "default", True: "--equal-time"}[et], "N": 40, "alpha": 0.01, "true ratio": truth, **res})
    return rows


def _gate_trials(make_pair: Callable[[int], tuple], reference, trials: int, alpha: float, n_boot: int) -> dict[str, float]:
    """The whole gate (``compare`` with its bias check) on ``trials`` pairs of unchanged, unbiased sets."""
    from ese_toolkit.gates import compare

    c: Counter[str] = Counter()
    for t in range(trials):
        base, cand = make_pair(t)
        r = compare(base, cand, reference=reference, alpha=alpha, n_boot=n_boot, workers=1, seed=t)
        c["regression"] += r.verdict == "regression"
        c["improvement"] += r.verdict == "improvement"
        c["ratio inconclusive"] += r.verdict == "inconclusive"
        c["bias check inconclusive"] += r.bias is not None and r.bias.verdict == "inconclusive"
        c["biased"] += r.biased
        c["gate fails (inconclusive = fail)"] += r.failed
        c["gate fails (inconclusive = pass)"] += r.verdict == "regression" or r.biased
    keys = ("regression", "improvement", "ratio inconclusive", "biased", "bias check inconclusive", "gate fails (inconclusive = fail)", "gate fails (inconclusive = pass)")
    return {k: c[k] / trials for k in keys}


def _toy_pair(n: int, size: int, spp: int, algorithm: str = "pt") -> Callable[[int], tuple]:
    from ese_toolkit.render.toy import render

    def make(t: int) -> tuple[np.ndarray, np.ndarray]:
        seeds = 1_000_003 * (t + 1)
        sets = [np.stack([render(algorithm, width=size, height=size, spp=spp, seed=seeds + 2 * k + side) for k in range(n)]) for side in (0, 1)]
        return sets[0], sets[1]

    return make


def _mitsuba_renders(data: Path, runs: int) -> Path:
    from ese_toolkit.render.mitsuba import render_mitsuba

    ref = Path(__file__).resolve().parents[1] / "fixtures" / "cbox_path_spp1" / "reference.exr"
    d = data / "mitsuba_spp1"
    have = len(list((d / "renders").glob("*.exr"))) if (d / "renders").is_dir() else 0
    if have < runs:
        render_mitsuba(d, runs=runs, spp=1, max_depth=8, width=32, height=32, seed=500_000, reference=ref,
                       variant="scalar_rgb", workers=1, progress=False, overwrite=True)
    return d


def _mitsuba_pair(folder: Path, n: int) -> Callable[[int], tuple]:
    paths = sorted((folder / "renders").glob("*.exr"))

    def make(t: int) -> tuple[list[Path], list[Path]]:
        return paths[2 * t * n : (2 * t + 1) * n], paths[(2 * t + 1) * n : (2 * t + 2) * n]

    return make


def gate_table(*, trials: int = 100, n_boot: int = 1000, data: Path = Path("/work/data/compare_calibration")) -> list[dict[str, object]]:
    """Whole-gate false alarms at alpha 0.01 on unchanged, unbiased renderers (toy pt; Mitsuba 1 spp)."""
    from ese_toolkit.render.toy import reference

    rows = []
    for size, spp, n in ((32, 4, 40),):
        res = _gate_trials(_toy_pair(n, size, spp), reference(size, size), trials, 0.01, n_boot)
        rows.append({"case": f"toy pt vs pt, {size}x{size}, {n} x {spp} spp, exact reference", "trials": trials, **res})
    folder = _mitsuba_renders(data, 2 * 32 * max(trials, 100))  # rendered once for the full run
    res = _gate_trials(_mitsuba_pair(folder, 32), folder / "reference.exr", trials, 0.01, n_boot)
    rows.append({"case": "Mitsuba cbox path vs path, 32x32, 32 x 1 spp, 16384-spp reference", "trials": trials, **res})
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
    p.add_argument("--only", choices=("ratio", "timing", "gate"), default=None)
    a = p.parse_args(argv)
    t0 = time.time()
    if a.only in (None, "ratio"):
        _print(ratio_table(trials=60 if a.quick else 1000), "ratio test (mse_ratio_test + ratio_verdict), seeded trials")
    if a.only in (None, "timing"):
        _print(timing_table(trials=20 if a.quick else 200), "timing: the mode and the ratio test (ratio_gate), 40 renders a side, 40% time spread, alpha 0.01")
    if a.only in (None, "gate"):
        _print(gate_table(trials=5 if a.quick else 100), "whole gate (compare: ratio test and bias check at alpha/2 each), alpha 0.01")
    print(f"\n({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
