"""What the outputs of ``ese analyze --out`` cost: each EXR in each lossless compression, and each default figure.

Run: ``python benchmarks/bench_outputs.py [--folder DIR --reference REF ...] [--synthetic] [--repeat 3]``.

For each analysis (by default the committed render fixtures ``fixtures/luxcore_paper/pt`` and
``fixtures/cycles/spp4`` at their size; ``--synthetic`` adds the 1920 x 1080 noise set of
``bench_analyze.py``, N = 8; ``--folder``/``--reference`` (repeatable) add your own renders,
e.g. a real 1080p set) it prints, per EXR output of :meth:`Analysis.save
<ese_toolkit.analysis.Analysis.save>` (``mean``, ``std``, ``sdpp``, ``spectrum``,
``mean_error``, ``error_*``) and per compression of
:data:`ese_toolkit.io.exr.WRITE_COMPRESSIONS`: the file size against the raw float32 pixels,
and the CPU milliseconds per MB of writing it (best of ``--repeat``, one thread), then the
choice :data:`ese_toolkit.analysis.result.SAVED_COMPRESSION` made. Then the CPU seconds of
each default figure (warm: matplotlib imported, one throwaway set drawn first), what
:func:`ese_toolkit.plots.fork.kind_cost` predicts, and the whole ``Analysis.save`` (CPU of
this process and of the forked child). Every written file is read back and compared bit
for bit with the float32 array (the compression is lossless).

CPU seconds (``time.process_time``) move far less than wall seconds on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]

HERE = Path(__file__).resolve().parent
FIX = HERE.parent / "fixtures"


def _images(a) -> dict[str, np.ndarray]:
    from ese_toolkit.spectra import convention_of

    out = {"mean": a.mean_image, "std": a.std_image, "sdpp": a.sdpp_image,
           "spectrum": convention_of(a.options["convention"]).display(a.power_image), "mean_error": a.mean_error_image}
    return {**out, **{f"error_{k}": v for k, v in a.examples.items()}}


def _write_table(a, tmp: Path, repeat: int) -> None:
    from ese_toolkit.analysis.result import SAVED_COMPRESSION
    from ese_toolkit.io import read_image, write_exr
    from ese_toolkit.io.exr import WRITE_COMPRESSIONS

    print(f"{'output':14s} {'raw MB':>7s}  " + "  ".join(f"{c:>15s}" for c in WRITE_COMPRESSIONS) + "   chosen")
    print(f"{'':14s} {'':>7s}  " + "  ".join(f"{'size  ms/MB':>15s}" for _ in WRITE_COMPRESSIONS))
    for name, img in _images(a).items():
        raw = np.size(img) * 4
        cells = []
        for comp in WRITE_COMPRESSIONS:
            p = tmp / f"{name}.{comp}.exr"
            best = min(_cpu(lambda: write_exr(p, img, compression=comp)) for _ in range(repeat))
            back = np.asarray(read_image(p).pixels, dtype=np.float32)
            want = np.asarray(img, dtype=np.float32).reshape(back.shape)
            if not np.array_equal(back.view(np.uint32), want.view(np.uint32)):
                raise SystemExit(f"{name} {comp}: the pixels read back differ")
            cells.append(f"{p.stat().st_size / raw:6.3f} {1e3 * best / (raw / 1e6):7.2f}")
            p.unlink()
        print(f"{name:14s} {raw / 1e6:7.2f}  " + "  ".join(f"{c:>15s}" for c in cells) + f"   {SAVED_COMPRESSION.get(name, 'RLE')}")


def _cpu(fn) -> float:
    t = time.process_time()
    fn()
    return time.process_time() - t


def _figures(a, tmp: Path, repeat: int) -> None:
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import scipy.special  # noqa: F401

    from ese_toolkit.plots import ANALYSIS_PLOTS, make_figure, save_figure
    from ese_toolkit.plots.fork import kind_cost

    _ = a.bias_variance
    for k in ANALYSIS_PLOTS:
        save_figure(make_figure(k, [a]), tmp / f"{k}.png")
    mp = a.width * a.height / 1e6
    got = {k: min(_cpu(lambda: save_figure(make_figure(k, [a]), tmp / f"{k}.png")) for _ in range(repeat)) for k in ANALYSIS_PLOTS}
    print(f"figures at {a.width}x{a.height} ({mp:.2f} MP), CPU s (best of {repeat}) / kind_cost():  "
          + ", ".join(f"{k} {v:.3f}/{kind_cost(k, mp):.3f}" for k, v in got.items()) + f";  sum {sum(got.values()):.2f}")
    r0, t0, w0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.process_time(), time.perf_counter()
    a.save(tmp / "saved")
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"Analysis.save: {time.perf_counter() - w0:.2f} s wall, {time.process_time() - t0:.2f} CPU s here (the EXR thread included), "
          f"{r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime:.2f} CPU s in the figures' child")


def _sets(args) -> list[tuple[str, str, str]]:
    sets = [("luxcore_paper/pt", str(FIX / "luxcore_paper" / "pt"), str(FIX / "luxcore_paper" / "reference.exr")),
            ("cycles/spp4", str(FIX / "cycles" / "spp4"), str(FIX / "cycles" / "reference.exr"))]
    if args.synthetic:
        sys.path.insert(0, str(HERE))
        from bench_analyze import write_set

        files, ref = write_set(Path(args.data or tempfile.mkdtemp(prefix="ese-outputs-")) / "hd", 8, 1920, 1080)
        sets.append(("synthetic 1920x1080", str(files[0].parent), str(ref)))
    sets += [(f"{Path(f).parent.name}/{Path(f).name}", f, r) for f, r in zip(args.folder, args.reference)]
    return sets


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", action="append", default=[], help="a render folder (repeatable; with --reference)")
    ap.add_argument("--reference", action="append", default=[], help="its reference")
    ap.add_argument("--synthetic", action="store_true", help="add the 1920x1080 noise set of bench_analyze.py (N=8)")
    ap.add_argument("--data", help="keep the synthetic set there")
    ap.add_argument("--color", default="luminance")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    if len(args.folder) != len(args.reference):
        ap.error("give one --reference per --folder")
    import ese_toolkit as ese

    print(f"# {platform.platform()}, python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for label, folder, ref in _sets(args):
        a = ese.analyze(folder, ref, color=args.color)
        print(f"\n## {label}: {a.n} renders, {a.width}x{a.height}, {args.color}")
        with tempfile.TemporaryDirectory(prefix="ese-outputs-") as tmp:
            _write_table(a, Path(tmp), args.repeat)
            _figures(a, Path(tmp), args.repeat)


if __name__ == "__main__":
    main()
