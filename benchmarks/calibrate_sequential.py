"""Calibration of sequential looks (``ese check --sequential``): false alarms over loops of up to 5 looks.

Each loop is one CI job on an unbiased render set with an exact reference:
render ``N_1`` renders, check at the first look's level; on "inconclusive"
render more and check again (the same renders plus the new ones), up to
``--looks`` looks. Two schedules of the look sizes:

- ``doubling``: 16, 32, 64, 128, 256 renders, fixed in advance (the union
  bound over the looks is exact);
- ``asks``: the next look has the renders the verdict asks for,
  ``max(renders_needed, 1.5 N)``, capped at ``--cap`` (sizes chosen by the
  data: the bound is approximate, so it is measured).

Three arms on the same renders: ``sequential`` (look ``k`` at
``alpha x 6/(pi^2 k^2)``, through :mod:`ese_toolkit.gates.sequential`'s
state), ``naive`` (every look at ``alpha``: what a job that simply checks
again does), and ``every look`` (sequential levels, but looking on whatever
the verdict, the worst case for false alarms). The table: false alarms
(loops called biased at some look), loops still inconclusive after the last
look, mean looks, and mean renders at the end of the decided loops.

    nice -n 10 python benchmarks/calibrate_sequential.py --out sequential.md
    python benchmarks/calibrate_gates.py --sequential      # the same, from the gates' script
    python benchmarks/calibrate_sequential.py --quick
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
import zlib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _calibration_data as data  # noqa: E402

from ese_toolkit.gates import check  # noqa: E402
from ese_toolkit.gates.sequential import new_state, next_look, outcome, record, render_files  # noqa: E402

__all__ = ["KINDS", "SCHEDULES", "run_loop", "sequential_table", "main"]

#: Unbiased pixel noise the loops run on (``_calibration_data.PIXELS``, and ``lognormal``: exp(N(0, 1)), skewness 6.2).
KINDS = ("exponential", "lognormal", "fireflies", "zero_inflated")
#: Look-size schedules.
SCHEDULES = ("doubling", "asks")
_ARMS = ("sequential", "naive", "every look")


def _pixels(kind: str, n: int, rng: np.random.Generator, shape) -> tuple[np.ndarray, np.ndarray]:
    if kind == "lognormal":
        return np.exp(rng.normal(0.0, 1.0, (n, *shape))), np.full(shape, math.exp(0.5))
    return data.pixel_set(kind, n, rng, shape=shape)


def _next_size(n: int, result, schedule: str, cap: int) -> int:
    if schedule == "doubling":
        return min(2 * n, cap)
    want = result.renders_needed or 2 * n
    return min(max(int(want), math.ceil(1.5 * n)), cap)


def run_loop(x: np.ndarray, ref: np.ndarray, *, alpha: float, arm: str, schedule: str, looks: int, first: int, cap: int) -> dict:
    """One CI job on the renders ``x`` (``cap x H x W``, used as a growing prefix): the verdicts of its looks.

    Returns ``{"alarm": called biased at some look, "verdicts": [...], "sizes": [...]}``.
    """
    state = new_state("check", alpha=alpha)
    n, verdicts, sizes = first, [], []
    for _ in range(looks):
        files = render_files(x[:n])
        _, a = next_look(state, files)
        r = check(x[:n], ref, alpha=alpha if arm == "naive" else a)
        verdict, final = outcome(r)
        state = record(state, files, verdict=verdict, final=final and arm != "every look")
        verdicts.append(verdict)
        sizes.append(n)
        if (final and arm != "every look") or n >= cap:
            break
        n = _next_size(n, r, schedule, cap)
    return {"alarm": "biased" in verdicts, "verdicts": verdicts, "sizes": sizes}


def _row(kind: str, schedule: str, arm: str, *, loops: int, alpha: float, looks: int, first: int, cap: int, shape) -> str:
    rng = np.random.default_rng(zlib.crc32(f"sequential {kind}".encode()))  # the same renders for every arm and schedule
    t0 = time.perf_counter()
    res = []
    for _ in range(loops):
        x, ref = _pixels(kind, cap, rng, shape)
        res.append(run_loop(x, ref, alpha=alpha, arm=arm, schedule=schedule, looks=looks, first=first, cap=cap))
    alarms = sum(r["alarm"] for r in res)
    open_end = sum(r["verdicts"][-1] == "inconclusive" for r in res)
    done = [r["sizes"][-1] for r in res if r["verdicts"][-1] != "inconclusive"]
    first_inc = sum(r["verdicts"][0] == "inconclusive" for r in res)
    mean_n = f"{np.mean(done):.1f}" if done and arm != "every look" else "-"
    top = _upper(alarms, loops)
    return (
        f"| {kind} | {schedule} | {arm} | {loops} | {alarms} ({alarms / loops:.1%}, <= {top:.1%}) | {first_inc} ({first_inc / loops:.0%}) | "
        f"{open_end} ({open_end / loops:.1%}) | {np.mean([len(r['sizes']) for r in res]):.2f} | {mean_n} | {time.perf_counter() - t0:.0f} s |"
    )


def _upper(k: int, n: int, level: float = 0.95) -> float:
    """Clopper-Pearson one-sided upper confidence bound of a rate seen ``k`` times in ``n``."""
    from scipy.stats import beta

    return 1.0 if k >= n else float(beta.ppf(level, k + 1, n - k))


_HEAD = (
    "| noise | schedule | arm | loops | false alarms (biased at some look; 95% upper bound) | inconclusive at look 1 | inconclusive at the end | "
    "mean looks | mean renders to a verdict | time |\n|---|---|---|---|---|---|---|---|---|---|"
)


def sequential_table(emit, *, quick: bool = False, alpha: float = 0.01, loops: int = 200, looks: int = 5, first: int = 16,
                     cap: int = 256, shape=(16, 16), kinds=KINDS, arms=_ARMS) -> None:
    """Emit the sequential looks' calibration table (``quick``: 10 loops, one noise)."""
    if quick:
        loops, kinds = 10, kinds[:1]
    emit(f"\n### Sequential looks: {loops} loops of up to {looks} looks, N_1 = {first}, cap {cap}, {shape[0]}x{shape[1]}, alpha = {alpha:g}\n\n{_HEAD}")
    for kind in kinds:
        for schedule in SCHEDULES:
            for arm in arms:
                emit(_row(kind, schedule, arm, loops=loops, alpha=alpha, looks=looks, first=first, cap=cap, shape=shape))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 loops of one noise (smoke run)")
    ap.add_argument("--alpha", type=float, default=0.01)
    ap.add_argument("--loops", type=int, default=200)
    ap.add_argument("--looks", type=int, default=5)
    ap.add_argument("--cap", type=int, default=256, help="most renders a loop may reach")
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma-separated noise kinds")
    ap.add_argument("--arms", default=",".join(_ARMS), help="comma-separated arms: " + ", ".join(_ARMS))
    ap.add_argument("--out", type=Path, default=None, help="append the table to this file as it comes")
    a = ap.parse_args(argv)
    emit = data.emitter(a.out)

    t0 = time.perf_counter()
    emit(f"## sequential looks ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.processor() or platform.machine()}, {'quick' if a.quick else 'full'})")
    sequential_table(emit, quick=a.quick, alpha=a.alpha, loops=a.loops, looks=a.looks, cap=a.cap, kinds=tuple(a.kinds.split(",")),
                     arms=tuple(a.arms.split(",")))
    emit(f"\nelapsed: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
