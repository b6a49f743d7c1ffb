"""Main-process seconds of each stage of ``ese check`` after the read pass, on 1 and 2 test threads.

Usage::

    python benchmarks/bench_check_stages.py FOLDER --reference REF [--repeat 3] [--threads 1,2]

The read pass (:func:`ese_toolkit.gates.check.gather_check`) runs once, on
the default workers; then the test stage (:func:`~ese_toolkit.gates.check.run_check`:
the tile levels, the whole image, the verdict) and the outputs
(:meth:`~ese_toolkit.gates.result.CheckResult.save`: maps, JSON, and the
figure in a forked child) are timed ``--repeat`` times for each thread
count; the table prints the minimum wall and this process' CPU seconds
(``time.process_time``: every thread of this process, not the child).
matplotlib is imported before, as ``ese check`` imports it while its
workers read.
The results of every thread count are compared bit for bit.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _timed(fn, repeat: int):
    best, out = None, None
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        got = (time.perf_counter() - w, time.process_time() - c)
        best = got if best is None or got[0] < best[0] else best
    return best, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--reference", "-r", default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    a = ap.parse_args(argv)

    import numpy as np

    from ese_toolkit.gates import multiscale, screen, threads
    from ese_toolkit.gates.check import gather_check, run_check

    w, c = time.perf_counter(), time.process_time()
    inputs = gather_check(a.folder, a.reference)
    read = (time.perf_counter() - w, time.process_time() - c)
    run_check(inputs)  # warm: scipy, the first calls
    import matplotlib.backends.backend_agg  # noqa: F401  (ese check imports it while the workers read)
    import matplotlib.figure  # noqa: F401
    print(f"ese check stages after the read pass: {a.folder}, {inputs.renders.n} renders of {inputs.renders.shape[1]}x{inputs.renders.shape[0]}")
    print(f"{'stage':38s} {'threads':>7s} {'wall s':>8s} {'CPU s':>8s}")
    print(f"{'read pass (gather_check, once)':38s} {'-':>7s} {read[0]:8.3f} {read[1]:8.3f}")
    results = {}
    for n in (int(x) for x in a.threads.split(",")):
        for mod in (threads, multiscale, screen):
            mod.THREADS = n
        (tw, tc), res = _timed(lambda: run_check(inputs), a.repeat)
        results[n] = res
        print(f"{'tests (levels, image, verdict)':38s} {n:7d} {tw:8.3f} {tc:8.3f}")
        with tempfile.TemporaryDirectory() as d:
            (sw, sc), _ = _timed(lambda: res.save(Path(d) / f"out{time.perf_counter_ns()}"), a.repeat)
        print(f"{'outputs (maps, JSON; figure forked)':38s} {n:7d} {sw:8.3f} {sc:8.3f}")
    first = next(iter(results.values()))
    same = all(np.array_equal(r.p_map, first.p_map, equal_nan=True) and r.to_dict() == first.to_dict() for r in results.values())
    print(f"verdict {first.verdict}; the same numbers on every thread count: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
