"""End-to-end speed of ``ese check`` and ``ese compare``, as a user runs them, against decoding the same files.

Run: ``python benchmarks/bench_gates.py [--n 120] [--repeat 1] [--data /work/data/bench]``.

Uses the ``2 n`` float RGB ZIP EXRs of 512 x 512 that
``benchmarks/bench_analyze.py`` caches (``DATA/renders`` with
``DATA/renders-reference.exr``) when they are there, else writes them with
its :func:`write_set` into a temporary folder. The first ``n`` renders are
the checked set and the compare baseline, the next ``n`` the compare
candidate (linked into a temporary folder; the data are never written).
Every timed command is a fresh process, timed from its start to its exit
(the wall time a user waits), with the CPU seconds of its whole process
tree; the best of ``--repeat`` runs (the spread is printed: the machine may
be shared). Rows:

- ``decode``: reading every channel of the ``n`` files in one process with
  OpenEXR (the I/O floor of a one-process command);
- ``check``: ``ese check SET --reference REF --out OUT`` (the verdict,
  p-value maps and the figure are always written);
- ``compare``: ``ese compare BASELINE CANDIDATE --reference REF --json J``
  (both sides analysed, the candidate checked for bias);
- ``--pool``: whether check's read pass would pay in the worker pool, in
  this process: :func:`~ese_toolkit.gates.pixel_moments` at every level in one
  pass, against 8 chunks on a 2-worker :func:`~ese_toolkit.parallel.map_chunks`
  pool with the moments shipped back and merged (no self-convergence).

No assertions: the figures go in ``docs/ci.md`` with the machine and date.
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

__all__ = ["main"]

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

_DECODE = r"""
import json, sys
import OpenEXR
for p in json.loads(sys.argv[1]):
    with OpenEXR.File(p, separate_channels=True) as f:
        for part in f.parts:
            for ch in part.channels.values():
                _ = ch.pixels
"""


_ROOT = [ROOT]  # the checkout the commands run from (--root)


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(_ROOT[0]), os.environ.get("PYTHONPATH", "")])}


def _cpu_children() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd: list[str], ok: tuple[int, ...] = (0,)) -> tuple[float, float]:
    """(wall seconds from start to exit, CPU seconds of the process tree)."""
    c0 = _cpu_children()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t0
    if proc.returncode not in ok:
        raise RuntimeError(f"{' '.join(cmd[:4])} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return wall, _cpu_children() - c0


def _best(cmd: list[str], repeat: int, ok: tuple[int, ...] = (0,), before=None) -> tuple[float, float, float]:
    """(best wall, worst wall, CPU of the best run)."""
    runs = []
    for _ in range(repeat):
        if before is not None:
            before()
        runs.append(_timed(cmd, ok))
    runs.sort()
    return runs[0][0], runs[-1][0], runs[0][1]


def _sets(data: Path, tmp: Path, n: int) -> tuple[Path, Path, Path]:
    """(checked set / baseline, candidate, reference): links to the cached renders, else freshly written ones."""
    src, ref = data / "renders", data / "renders-reference.exr"
    files = sorted(src.glob("render_*.exr")) if src.is_dir() else []
    if len(files) < 2 * n or not ref.is_file():
        sys.path.insert(0, str(HERE))
        from bench_analyze import write_set

        files, ref = write_set(tmp / "renders", 2 * n, 512, 512)
    out = []
    for name, part in (("a", files[:n]), ("b", files[n : 2 * n])):
        d = tmp / name
        d.mkdir()
        for p in part:
            (d / p.name).symlink_to(p.resolve())
        out.append(d)
    return out[0], out[1], ref


_LEVELS = (1, 2, 4, 8, 16, 32, 64)


def _chunk_moments(files: list[str]) -> tuple[int, dict]:
    """One chunk's moments at every level, as a pooled read pass would ship them."""
    from ese_toolkit.gates import pixel_moments

    pm = pixel_moments(files, tile=1, also_tiles=_LEVELS, skewness=True)
    return pm.n, {k: pm.at_tile(k) for k in _LEVELS}


def _pool_rows(files: list[str], repeat: int) -> None:
    import numpy as np

    from ese_toolkit.gates import pixel_moments
    from ese_toolkit.parallel import map_chunks
    from ese_toolkit.stats import Moments

    def pooled() -> None:
        acc = {k: Moments(third=True) for k in _LEVELS}
        size = -(-len(files) // 8)
        for n, out in map_chunks(_chunk_moments, [files[i : i + size] for i in range(0, len(files), size)], state={}, workers=2):
            for k, (m, v, g) in out.items():
                o = Moments(third=True)
                o.n, o.mean, o.m2 = n, m, v * (n - 1)
                o.m3 = np.nan_to_num(g) * (v * (n - 1)) ** 1.5 / np.sqrt(n)  # shipped as moments; exact values do not matter here
                acc[k].merge(o)

    for what, fn in (("read pass, one process", lambda: pixel_moments(files, tile=1, also_tiles=_LEVELS, skewness=True)), ("read pass, 8 chunks on 2 workers, merged", pooled)):
        walls = []
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            walls.append(time.perf_counter() - t)
        print(f"{what:<48} {min(walls):>8.2f} {f'{min(walls):.2f}-{max(walls):.2f}':>12}")


def _row(what: str, r: tuple[float, float, float], dec: tuple[float, float, float]) -> None:
    print(f"{what:<48} {r[0]:>8.2f} {f'{r[0]:.2f}-{r[1]:.2f}':>12} {r[0] / dec[0]:>9.2f} {r[2]:>7.2f} {r[2] / dec[2]:>8.2f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=120, help="renders per set (default 120)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per row; the best is shown (default 1)")
    ap.add_argument("--data", type=Path, default=Path("/work/data/bench"), help="cached bench_analyze data (read only)")
    ap.add_argument("--pool", action="store_true", help="also time check's read pass in one process against a 2-worker pool")
    ap.add_argument("--root", type=Path, default=ROOT, help="the ese-toolkit checkout to time (default: this one), e.g. main for before/after")
    args = ap.parse_args(argv)
    _ROOT[0] = args.root.resolve()
    ese = [sys.executable, "-m", "ese_toolkit.cli"]
    with tempfile.TemporaryDirectory(prefix="bench-gates-") as t:
        tmp = Path(t)
        a, b, ref = _sets(args.data, tmp, args.n)
        print(f"# {platform.node()} {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {os.getloadavg()[0]:.2f}; N={args.n} 512x512 float RGB ZIP; code {_ROOT[0]}")
        print(f"{'what':<48} {'seconds':>8} {'spread':>12} {'/ decode':>9} {'CPU s':>7} {'CPU/dec':>8}")
        dec = _best([sys.executable, "-c", _DECODE, json.dumps([str(p) for p in sorted(a.iterdir())])], args.repeat)
        _row("decode only, one process, OpenEXR", dec, dec)
        out = tmp / "out"

        def clean() -> None:
            import shutil

            shutil.rmtree(out, ignore_errors=True)

        ok = (0, 1, 3)  # a verdict is an exit code; only bad input (2) is a failure here
        _row("ese check SET --reference REF --out OUT", _best([*ese, "check", str(a), "--reference", str(ref), "--out", str(out)], args.repeat, ok, clean), dec)
        _row("ese compare BASE CAND --reference REF --json J", _best([*ese, "compare", str(a), str(b), "--reference", str(ref), "--json", str(tmp / "v.json")], args.repeat, ok), dec)
        if args.pool:
            _pool_rows([str(p) for p in sorted(a.iterdir())], max(args.repeat, 2))


if __name__ == "__main__":
    main()
