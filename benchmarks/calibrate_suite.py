"""``ese check`` at its defaults on a render-test-suite-like set of Mitsuba 3 scenes (issue 21).

Each scene of :mod:`suite_scenes` gets a 16384-spp float32-film reference
with its per-sample variance image (Mitsuba's ``moment`` integrator), three
seed sets of 32 independent renders at the suite's budget (2e6 samples per
set: ``max(1, round(2e6 / (pixels * 32)))`` spp each) and, where the scene
has a ``depth_cut``, one set with ``max_depth`` lowered. Every set is
checked at alpha 0.01 against the reference as exact (``test="t"``) and
with its variance (``reference_std``/``reference_n``, Welch). The power
cases: emitters 1% too dark (the renders times 0.99: light transport is
linear in the emitted radiance, so this is the render with every emitter
scaled by 0.99, with the same samples) and the depth cut, counted where it
moves the image mean by 3% or more. Every false alarm is classified:
``precision`` (the failing elements are deterministic to the reference's
float32 accumulation), ``tail`` (the renders sit below the reference with
less variance than the reference's own per-sample variance implies: they
missed rare bright samples), ``image`` (only the whole-image test
rejects) or ``other``.

    nice -n 10 python benchmarks/calibrate_suite.py            # render what is missing, then evaluate
    python benchmarks/calibrate_suite.py --quick               # one seed set, no depth cuts
    python benchmarks/calibrate_suite.py --scenes cbox,spot --no-render

Renders are cached (``--cache``, default ``benchmarks/out/suite``, not
committed): a rerun only re-evaluates.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _suite_render as sr  # noqa: E402
from _suite_eval import evaluate_scene, print_tables  # noqa: E402
from suite_scenes import SCENES  # noqa: E402

from ese_toolkit.gates.screen import DEFAULT_RULE, SKEW_RULES  # noqa: E402

__all__ = ["render_missing", "main"]

CACHE = Path(__file__).resolve().parent / "out" / "suite"


def render_missing(names: list[str], cache: Path, *, sets: int, cut: bool, workers: int) -> float:
    """Render every missing job of ``names`` in ``workers`` processes; returns the summed render seconds."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    jobs = [j for n in names for j in sr.jobs_for(n, cache, sets=sets, cut=cut)]
    jobs.sort(key=lambda j: (j[1] != "ref", -SCENES[j[0]].size))  # the long references first
    if not jobs:
        return 0.0
    print(f"rendering {len(jobs)} jobs on {workers} processes", flush=True)
    pending: dict[str, list] = {}
    total = 0.0
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futs = [pool.submit(sr.run_job, *j) for j in jobs]
        for f in as_completed(futs):
            name, kind, index, res, dt = f.result()
            sr.store(cache, name, kind, index, res, pending)
            total += dt
            print(f"  {name} {kind} {index}: {dt:.1f} s", flush=True)
    return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one seed set, no depth cuts")
    ap.add_argument("--scenes", default=None, help="comma-separated scene names (default: all)")
    ap.add_argument("--cache", type=Path, default=CACHE)
    ap.add_argument("--no-render", action="store_true", help="evaluate only what is cached")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--alpha", type=float, default=0.01)
    ap.add_argument("--rules", default=",".join(SKEW_RULES), help=f"skewness rules of the screen to evaluate, of {', '.join(SKEW_RULES)}")
    ap.add_argument("--precision-off", action="store_true", help="also evaluate with reference_precision=0 (no float32 tolerance)")
    args = ap.parse_args(argv)
    names = list(SCENES) if args.scenes is None else [s.strip() for s in args.scenes.split(",") if s.strip()]
    bad = [n for n in names if n not in SCENES]
    if bad:
        print(f"unknown scene(s) {', '.join(bad)}; have {', '.join(SCENES)}", file=sys.stderr)
        return 2
    sets = 1 if args.quick else sr.SEED_SETS
    t0 = time.perf_counter()
    rt = 0.0 if args.no_render else render_missing(names, args.cache, sets=sets, cut=not args.quick, workers=args.workers)
    t1 = time.perf_counter()
    have = [n for n in names if (args.cache / n / "ref.npz").exists() and (args.cache / n / "set0.npy").exists()]
    data = {n: sr.load(args.cache, n) for n in have}
    rules = [r.strip() for r in args.rules.split(",") if r.strip()]
    for rule, precision in [(r, p) for r in rules for p in ((None, 0.0) if args.precision_off else (None,))]:
        rows = [evaluate_scene(n, data[n], alpha=args.alpha, sets=sets, cut=not args.quick, precision=precision, rule=rule) for n in have]
        tol = "reference precision: the default" if precision is None else "reference_precision = 0"
        print(f"\n### screen rule {rule!r}{' (default)' if rule == DEFAULT_RULE else ''}, {tol}: {SKEW_RULES[rule]}")
        print_tables(rows, alpha=args.alpha)
    print(f"\nrender: {rt:.0f} s of worker time ({t1 - t0:.0f} s wall); evaluation: {time.perf_counter() - t1:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
