"""CPU per file of the toolkit's EXR reader (its scanline fast path) against ``OpenEXR.File``, in one run.

Run: ``python benchmarks/bench_read.py [--n 40] [--repeat 5]``.

Writes ``n`` files of each kind into a temporary folder (512 x 512, noise on
a smooth image, as renders are), then times, in this process, best of
``--repeat`` passes over the files:

- ``OpenEXR.File``: ``OpenEXR.File(path, separate_channels=True)`` and every
  channel's pixels (what ``read_exr`` did before the fast path);
- ``read_image``: :func:`ese_toolkit.io.read_image` of the default layer
  (the fast path for single-part scanline NO/ZIPS/ZIP files; the same bits).

Kinds: RGB float ZIP (the analysis benchmark's renders), a Blender-style
single-part multilayer ZIP file (``ViewLayer.Combined.RGBA`` plus 12 AOV
channels, of which the reader converts only the three it returns), and, for
contrast, RGB half ZIPS and RGB float uncompressed, which the fast path
leaves to OpenEXR (marked). The ratio column is ``read_image /
OpenEXR.File``; for half files ``read_image`` also converts to float32.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _write(folder: Path, kind: str, n: int, rng: np.random.Generator) -> list[Path]:
    import OpenEXR

    comp = {"zip": OpenEXR.ZIP_COMPRESSION, "zips": OpenEXR.ZIPS_COMPRESSION, "none": OpenEXR.NO_COMPRESSION}
    y, x = np.mgrid[0:512, 0:512] / 512
    base = (0.3 + 0.2 * np.sin(6 * x) * np.cos(4 * y)).astype(np.float32)
    paths = []
    for i in range(n):
        noise = lambda: (base + rng.gamma(0.5, 0.1, base.shape).astype(np.float32))  # noqa: E731
        if kind == "blender":
            ch = {f"ViewLayer.Combined.{c}": noise() for c in "RGBA"}
            ch.update({f"ViewLayer.{aov}.{c}": noise() for aov in ("DiffCol", "Normal", "Emit", "Vector") for c in "XYZ"})
            header = {"compression": comp["zip"], "type": OpenEXR.scanlineimage}
        else:
            dtype = np.float16 if kind == "half-zips" else np.float32
            ch = {c: noise().astype(dtype) for c in "RGB"}
            header = {"compression": comp[kind.split("-")[-1] if "-" in kind else kind], "type": OpenEXR.scanlineimage}
        p = folder / f"{kind}_{i:03d}.exr"
        with OpenEXR.File(header, ch) as f:
            f.write(str(p))
        paths.append(p)
    return paths


def _openexr(p: Path) -> None:
    import OpenEXR

    with OpenEXR.File(str(p), separate_channels=True) as f:
        for part in f.parts:
            for ch in part.channels.values():
                _ = ch.pixels


def _best(fn, paths: list[Path], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        for p in paths:
            fn(p)
        best = min(best, (time.process_time() - t) / len(paths))
    return best * 1000


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from ese_toolkit.io import read_image
    from ese_toolkit.io.exr_scanline import scanline_layout

    rng = np.random.default_rng(0)
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {args.n} files of 512 x 512 per kind, CPU ms per file, best of {args.repeat}")
    print(f"{'kind':<28} {'MB/file':>8} {'OpenEXR.File':>13} {'read_image':>11} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for kind, label in (("zip", "RGB float ZIP"), ("blender", "Blender multilayer, 3 of 16"), ("half-zips", "RGB half ZIPS"), ("none", "RGB float NO")):
            paths = _write(Path(tmp), kind, args.n, rng)
            if scanline_layout(paths[0].read_bytes()) is None:
                label += " (OpenEXR)"  # not a fast-path file: read_image hands it to OpenEXR
            a = _best(_openexr, paths, args.repeat)
            b = _best(read_image, paths, args.repeat)
            mb = sum(p.stat().st_size for p in paths) / len(paths) / 2**20
            print(f"{label:<28} {mb:>8.2f} {a:>13.2f} {b:>11.2f} {b / a:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
