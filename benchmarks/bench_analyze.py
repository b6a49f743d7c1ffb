"""Time ``ese.analyze`` against merely decoding the same EXRs, and measure its peak memory.

Run: ``python benchmarks/bench_analyze.py [--sizes 120,240] [--res 512] [--workers N]``.

Writes ``max(sizes)`` float32 RGB ZIP EXRs of ``res x res`` (a smooth
reference plus Gaussian noise) and a reference into a temporary folder, then
for each ``N`` in ``sizes``:

- ``decode``: the time to read every channel of the first ``N`` files with
  OpenEXR in this one process (the I/O floor of a serial tool);
- ``cold``: ``ese.analyze`` (default workers) in a fresh Python process, the
  first call, which starts the worker pool (what ``ese analyze`` pays);
- ``warm``: a second call in that process (the pool is reused);
- ``peak MB``: the largest sum of the resident set sizes of that process and
  all its descendants (sampled every 10 ms with psutil when available), and
  the main process's own ``ru_maxrss``.

Targets (2 cores): ``warm / decode <= 0.6``; peak memory at N=120 and N=240
within 25 % of each other.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main", "write_set", "decode_time"]

_CHILD = r"""
import json, resource, sys, threading, time
paths = json.loads(sys.argv[1]); ref = sys.argv[2]; workers = json.loads(sys.argv[3])
peak = [0]
cpu = {}
stop = threading.Event()
try:
    import psutil
    me = psutil.Process()
    def sample():
        while not stop.is_set():
            try:
                procs = [me, *me.children(recursive=True)]
                total = 0
                for p in procs:
                    try:
                        total += p.memory_info().rss
                        if p.pid != me.pid:
                            t = p.cpu_times()
                            cpu[p.pid] = t.user + t.system
                    except psutil.Error:
                        pass
                peak[0] = max(peak[0], total)
            except psutil.Error:
                pass
            stop.wait(0.01)
    threading.Thread(target=sample, daemon=True).start()
except ImportError:
    psutil = None
import ese_toolkit as ese
t0 = time.perf_counter()
r = ese.analyze(paths, ref, workers=workers, examples=False)
cold = time.perf_counter() - t0
c0 = time.process_time() + sum(cpu.values())
t0 = time.perf_counter()
r = ese.analyze(paths, ref, workers=workers, examples=False)
warm = time.perf_counter() - t0
time.sleep(0.05)
stop.set()
cpu_warm = time.process_time() + sum(cpu.values()) - c0
print(json.dumps({"cold": cold, "warm": warm, "n": r.n, "emse": r.expected_mse.value,
                  "peak_tree_mb": peak[0] / 2**20 if psutil else None, "cpu_warm": cpu_warm if psutil else None,
                  "maxrss_self_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def write_set(folder: Path, n: int, res: int, *, seed: int = 0) -> tuple[list[Path], Path]:
    """``n`` renders and a reference (float32 RGB, ZIP) in ``folder``."""
    import numpy as np

    from ese_toolkit.io import write_exr

    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:res, 0:res] / res
    base = 0.3 + 0.2 * np.sin(6 * x) * np.cos(4 * y)
    ref = np.stack([base, 0.8 * base, 0.6 * base + 0.1 * x], axis=-1)
    write_exr(folder / "reference.exr", ref)
    paths = []
    for i in range(n):
        p = folder / f"render_{i:04d}.exr"
        write_exr(p, (ref + rng.normal(0.0, 0.05, ref.shape)).astype(np.float32))
        paths.append(p)
    return paths, folder / "reference.exr"


def decode_time(paths: list[Path]) -> float:
    """CPU seconds to decode every channel of ``paths`` with OpenEXR in this process.

    CPU time, not wall time, so that other load on the machine does not
    flatter the ratio (single-threaded decoding: the two are equal on an idle machine).
    """
    import OpenEXR

    t0 = time.process_time()
    for p in paths:
        with OpenEXR.File(str(p), separate_channels=True) as f:
            for part in f.parts:
                for ch in part.channels.values():
                    _ = ch.pixels
    return time.process_time() - t0


def _analyze_in_child(paths: list[Path], ref: Path, workers: int | None) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps([str(p) for p in paths]), str(ref), json.dumps(workers)],
        capture_output=True, text=True, env=env, check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="120,240", help="Render counts, comma-separated.")
    ap.add_argument("--res", type=int, default=512, help="Image width and height.")
    ap.add_argument("--workers", type=int, default=None, help="Workers for analyze (default: all cores).")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    from ese_toolkit.parallel import default_workers

    print(f"# {platform.platform()}, python {platform.python_version()}, {os.cpu_count()} CPUs, {default_workers()} usable; workers={args.workers or default_workers()}")
    with tempfile.TemporaryDirectory(prefix="ese-bench-") as tmp:
        t0 = time.perf_counter()
        paths, ref = write_set(Path(tmp), max(sizes), args.res)
        mb = sum(p.stat().st_size for p in paths) / 2**20
        print(f"# wrote {len(paths)} {args.res}x{args.res} RGB float ZIP EXRs ({mb:.0f} MB) in {time.perf_counter() - t0:.1f} s")
        decode_time(paths[:10])  # warm the page cache and the imports
        rows = []
        for n in sizes:
            sub = paths[:n]
            dec = decode_time(sub)
            r = _analyze_in_child(sub, ref, args.workers)
            rows.append((n, dec, r))
        print()
        print(f"{'N':>5} {'decode s':>9} {'cold s':>8} {'warm s':>8} {'cold/dec':>9} {'warm/dec':>9} {'CPU s (warm)':>13} {'CPU/dec':>8} {'peak MB (tree)':>15} {'maxrss main MB':>15}")
        for n, dec, r in rows:
            tree = f"{r['peak_tree_mb']:.0f}" if r["peak_tree_mb"] is not None else "n/a"
            c = r.get("cpu_warm")
            cs = f"{c:>13.2f} {c / dec:>8.2f}" if c else f"{'n/a':>13} {'n/a':>8}"
            print(f"{n:>5} {dec:>9.2f} {r['cold']:>8.2f} {r['warm']:>8.2f} {r['cold'] / dec:>9.2f} {r['warm'] / dec:>9.2f} {cs} {tree:>15} {r['maxrss_self_mb']:>15.0f}")
        print("\ndecode: OpenEXR, one process, CPU s; cold: first analyze in a fresh process (starts the pool);")
        print("warm: second call (pool reused); CPU: all processes of the warm call (/ cores = ideal wall time)")
        if len(rows) >= 2 and all(r["peak_tree_mb"] for _, _, r in rows):
            a, b = rows[0][2]["peak_tree_mb"], rows[-1][2]["peak_tree_mb"]
            print(f"\npeak memory N={rows[-1][0]} / N={rows[0][0]}: {b / a:.2f} (target: within 1 +- 0.25)")


if __name__ == "__main__":
    main()
