"""What the analysis cache writes, and what a run costs with it: fresh, grown by appended renders, rerun.

Run: ``python benchmarks/bench_cache.py [--n 120] [--size 512] [--repeat 3] [--data DIR]``.

Writes ``n`` float32 RGB ZIP EXRs of ``size x size`` (``bench_analyze.write_set``)
and times ``ese analyze FOLDER -r REF --out OUT --quiet`` (defaults: figures,
report, cache) in fresh processes: ``fresh`` (empty OUT), ``grown`` (OUT
holds the cache of the first ``n - n // 12`` renders, the rest appended) and
``rerun`` (everything cached). Each row gives the wall and CPU seconds
(median of ``--repeat`` runs, the process and its workers) and the bytes of
the array files written into ``OUT/.ese-cache`` during the run (every
file a worker or the main process wrote there, counted as it is moved into
place, including those compaction later deletes), and what the cache holds
afterwards. The figures are recorded in ``docs/scale.md``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_analyze import write_set  # noqa: E402

#: Run in the timed process: counts the bytes of every array file written, then runs the CLI.
_COUNTING = """
import contextlib, os, sys
import ese_toolkit.arrayfile as af
log, atomic = os.environ["ESE_BENCH_LOG"], af.atomic_file
@contextlib.contextmanager
def counted(path):
    with atomic(path) as f:
        yield f
        n = f.tell()
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    os.write(fd, f"{n}\\t{os.path.abspath(path)}\\n".encode())
    os.close(fd)
af.atomic_file = counted
from ese_toolkit.cli import main
sys.argv = ["ese", *sys.argv[1:]]
main()
"""


def _run(renders: Path, ref: Path, out: Path, log: Path) -> tuple[float, float, int]:
    """``(wall s, CPU s of the process and its children, bytes written under OUT/.ese-cache)``."""
    log.unlink(missing_ok=True)
    env = {**os.environ, "ESE_BENCH_LOG": str(log)}
    before = os.times()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _COUNTING, "analyze", str(renders), "-r", str(ref), "--out", str(out), "--quiet"],
                   env=env, check=True, cwd=out.parent)  # (not the checkout: PYTHONPATH chooses the toolkit)
    wall = time.perf_counter() - t0
    after = os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    cache = str((out / ".ese-cache").resolve())
    written = 0
    if log.is_file():
        for line in log.read_text().splitlines():
            size, path = line.split("\t", 1)
            written += int(size) if path.startswith(cache) else 0
    return wall, cpu, written


def _held(out: Path) -> int:
    return sum(p.stat().st_size for p in (out / ".ese-cache").rglob("*.arr"))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=120, help="Renders.")
    ap.add_argument("--size", type=int, default=512, help="Width and height.")
    ap.add_argument("--repeat", type=int, default=3, help="Runs per row (the median is printed).")
    ap.add_argument("--data", type=Path, default=None, help="Keep the generated renders here and reuse them.")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="ese-bench-cache-"))
    try:
        data = args.data or tmp / "data"
        files, ref = write_set(data / "set", args.n, args.size, args.size)
        first = tmp / "first"
        first.mkdir()
        for f in files[: args.n - args.n // 12]:
            os.symlink(f.resolve(), first / f.name)
        grown = tmp / "grown"
        rows = []
        for label in ("fresh", "grown", "rerun"):
            got = []
            for _ in range(args.repeat):
                out = tmp / "out"
                if label == "fresh":
                    shutil.rmtree(out, ignore_errors=True)
                elif label == "grown":
                    shutil.rmtree(out, ignore_errors=True)
                    shutil.rmtree(grown, ignore_errors=True)
                    _run(first, ref, out, tmp / "log")  # the cache of the first renders
                    shutil.copytree(first, grown, symlinks=True)
                    for f in files[len(list(first.iterdir())):]:
                        os.symlink(f.resolve(), grown / f.name)
                got.append(_run(grown if label == "grown" else data / "set", ref, out, tmp / "log"))
            wall, cpu, written = (statistics.median(x) for x in zip(*got))
            rows.append((label, wall, cpu, written / 1e6, _held(tmp / "out") / 1e6))
        print(f"ese analyze --out at {args.size}x{args.size}, N={args.n} (grown: {args.n - args.n // 12} cached + {args.n // 12} appended); "
              f"median of {args.repeat}")
        print(f"{'run':8} {'wall s':>8} {'CPU s':>8} {'cache MB written':>17} {'cache MB held':>14}")
        for label, wall, cpu, written, held in rows:
            print(f"{label:8} {wall:8.2f} {cpu:8.2f} {written:17.1f} {held:14.1f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
