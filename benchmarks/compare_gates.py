"""The peers, measured side by side: image-diff gates against ``ese check`` on Mitsuba's Cornell box.

Renderer teams gate with image diffs today. This script runs, on the same
total samples per CI run (64 spp), over seeded repetitions:

- OpenImageIO ``idiff`` with Blender's thresholds (``--fail 0.016 --failpercent 1``)
  and with thresholds tuned to about 1% false alarms;
- FLIP's mean error (``flip-evaluator``, HDR-FLIP) with a tuned threshold;
- Mitsuba 3's per-pixel z-test rule (re-implemented, see :func:`mitsuba_rule`);
- ``ese check`` on 16 renders at 4 spp.

Each diff-style gate sees one 64-spp image per run: the mean of the 16
independent 4-spp renders that ``ese check`` sees in the same run (with a box
filter a 64-spp render is exactly such a mean of independent samples). The
reference is a 4096-spp render with ``max_depth`` 8. Bias: the same renderer
cut to ``max_depth`` 6 (and 4).

Renders are cached under ``/work/data/peers`` (``--data``), never committed.

Usage::

    nice -n 10 python benchmarks/compare_gates.py            # full run
    nice -n 10 python benchmarks/compare_gates.py --quick    # smoke run
    python benchmarks/compare_gates.py --render-only

References
----------
.. [1] OpenImageIO idiff: https://openimageio.readthedocs.io (``idiff --fail --failpercent``).
.. [2] P. Andersson et al. FLIP: A Difference Evaluator for Alternating
   Images. HPG 2020; HDR-FLIP, 2021.
.. [3] Mitsuba 3, ``src/render/tests/test_render.py`` (z-test per pixel,
   Šidák-corrected, pass at >= 99.75% of pixels) and ``chi2.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]

_SIZE = 64
_SPP = 4
_PER_RUN = 16
_SETS = {  # name -> (max_depth, sets, seed offset)
    "unbiased": (8, 200, 0),
    "depth6": (6, 100, 100_000),
    "depth4": (4, 40, 200_000),
}
_QUICK_SETS = {"unbiased": 24, "depth6": 8, "depth4": 4}


def render_all(data: Path, *, quick: bool, workers: int) -> dict[str, Path]:
    """Render (or reuse) the reference and the 4-spp runs of every condition."""
    from ese_toolkit.render.mitsuba import render_mitsuba

    data.mkdir(parents=True, exist_ok=True)
    ref_dir = data / "reference"
    if not (ref_dir / "reference.exr").is_file():
        render_mitsuba(ref_dir, runs=1, spp=1, max_depth=8, width=_SIZE, height=_SIZE, seed=900_000,
                       reference_spp=4096, variant="scalar_rgb", workers=workers, progress=False, overwrite=True)
    ref = ref_dir / "reference.exr"
    out = {}
    for name, (depth, sets, seed) in _SETS.items():
        if quick:
            sets = _QUICK_SETS[name]
        runs = sets * _PER_RUN
        d = data / name
        have = len(list((d / "renders").glob("*.exr"))) if (d / "renders").is_dir() else 0
        if have < runs:
            t0 = time.time()
            render_mitsuba(d, runs=runs, spp=_SPP, max_depth=depth, width=_SIZE, height=_SIZE, seed=seed,
                           reference=ref, variant="scalar_rgb", workers=workers, progress=False, overwrite=True)
            print(f"rendered {name}: {runs} x {_SPP} spp, max_depth {depth}, in {time.time() - t0:.0f} s", flush=True)
        out[name] = d
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=Path("/work/data/peers"))
    p.add_argument("--quick", action="store_true", help="a smoke run with few sets")
    p.add_argument("--render-only", action="store_true")
    p.add_argument("--workers", type=int, default=1)
    a = p.parse_args(argv)
    data = a.data / ("quick" if a.quick else "full")
    render_all(data, quick=a.quick, workers=a.workers)
    if a.render_only:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
