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


def _idiff_exe() -> str:
    import OpenImageIO

    exe = Path(OpenImageIO.__file__).parent / "bin" / "idiff"
    if exe.is_file():
        return str(exe)
    found = shutil.which("idiff")
    if not found:
        raise SystemExit("idiff not found: pip install OpenImageIO")
    return found


def idiff_fails(exe: str, image: Path, reference: Path, *, fail: float, failpercent: float) -> bool:
    """Run OpenImageIO's ``idiff``; True when it reports FAILURE (exit code 2)."""
    r = subprocess.run([exe, "-q", "-fail", repr(fail), "-failpercent", repr(failpercent), "-warn", "1e30", str(image), str(reference)],
                       capture_output=True, text=True)
    if r.returncode not in (0, 1, 2):
        raise RuntimeError(f"idiff failed on {image}: {r.stdout} {r.stderr}")
    return r.returncode == 2


def idiff_critical(image: np.ndarray, reference: np.ndarray, failpercent: float) -> float:
    """The smallest ``--fail`` threshold at which ``idiff --failpercent P`` passes this image.

    idiff counts a pixel as failing when any channel's absolute difference
    exceeds the threshold and fails the image when more than P% of pixels do;
    so the critical threshold is the (100 - P)th percentile of the per-pixel
    largest channel difference.
    """
    d = np.abs(image - reference).max(axis=2).ravel()
    k = int(math.floor(failpercent / 100.0 * d.size))  # this many pixels may exceed
    return float(np.sort(d)[::-1][k])


def mitsuba_rule(image: np.ndarray, spp: int, reference: np.ndarray, reference_var: np.ndarray, *, significance: float = 0.01) -> bool:
    """Mitsuba 3's render-test rule; True when it rejects ("fails") the image.

    Re-implemented from ``src/render/tests/test_render.py`` of Mitsuba 3:
    ``z = |img - ref| sqrt(spp / max(var, 1e-4))`` per pixel and channel,
    with ``var`` the reference renderer's per-sample variance; ``p = 2 (1 -
    Phi(z))``; Šidák level ``1 - (1 - 0.01)^(1 / pixels)``; the image passes
    when at least 99.75% of the pixel-channel tests pass. (Mitsuba tests in
    XYZ; here in the renders' RGB.)
    """
    from scipy import stats

    z = np.abs(image - reference) * np.sqrt(spp / np.maximum(reference_var, 1e-4))
    p = 2.0 * stats.norm.sf(z)
    pixels = reference.shape[0] * reference.shape[1]
    alpha = 1.0 - (1.0 - significance) ** (1.0 / pixels)
    success = p > alpha
    return not (np.count_nonzero(success) / 3 >= 0.9975 * pixels)


def flip_mean(image: np.ndarray, reference: np.ndarray) -> float:
    """Mean HDR-FLIP error (``flip_evaluator.evaluate``, default viewing conditions)."""
    import flip_evaluator

    _, mean, _ = flip_evaluator.evaluate(np.ascontiguousarray(reference, dtype=np.float32), np.ascontiguousarray(image, dtype=np.float32), "HDR", applyMagma=False)
    return float(mean)


def _sets(folder: Path) -> list[list[Path]]:
    paths = sorted((folder / "renders").glob("*.exr"))
    return [paths[i : i + _PER_RUN] for i in range(0, len(paths) - _PER_RUN + 1, _PER_RUN)]


def _mean_image(paths: list[Path]) -> np.ndarray:
    from ese_toolkit.io import read_image

    return np.mean([read_image(p).pixels.astype(np.float64) for p in paths], axis=0)


def _check_verdict(paths: list[Path], reference: Path) -> str:
    from ese_toolkit.gates import check

    r = check(paths, reference)
    v = getattr(r, "verdict", None)
    return v if isinstance(v, str) else ("unbiased" if r.passed else "biased")


def evaluate(dirs: dict[str, Path], reference: Path, out: Path, *, previous: dict[str, object] | None = None) -> dict[str, object]:
    """All gates on every set; writes the 64-spp images beside the renders' cache and returns the counts.

    With ``previous`` (an earlier run's results) only ``ese check`` is rerun.
    """
    from ese_toolkit.io import read_image, write_exr

    exe = _idiff_exe()
    ref = read_image(reference).pixels.astype(np.float64)
    conds = {name: _sets(d) for name, d in dirs.items()}
    half = len(conds["unbiased"]) // 2
    tune, evals = conds["unbiased"][:half], conds["unbiased"][half:]
    out.mkdir(parents=True, exist_ok=True)
    # the reference renderer's per-sample variance (Mitsuba's rule), from the tuning renders: 4 x Var(4-spp pixel)
    from ese_toolkit.stats import Moments

    mom = Moments()
    for s in tune:
        for p in s:
            mom.add(read_image(p).pixels)
    ref_var = _SPP * mom.variance
    images: dict[str, list[Path]] = {}
    for name, sets in [("tune", tune), ("unbiased", evals), *((k, v) for k, v in conds.items() if k != "unbiased")]:
        images[name] = []
        for i, s in enumerate(sets):
            f = out / f"{name}_{i:03d}.exr"
            if not f.is_file():
                write_exr(f, _mean_image(s).astype(np.float32))
            images[name].append(f)
    if previous is not None:
        res = dict(previous)
        rows = {k: v for k, v in res["rows"].items() if not k.startswith("ese check")}
        res.update(_ese_rows(tune, evals, conds, reference))
        res["rows"] = {**rows, **res.pop("ese_rows")}
        return res
    px = {k: [read_image(f).pixels.astype(np.float64) for f in v] for k, v in images.items()}
    crit = np.array([idiff_critical(x, ref, 1.0) for x in px["tune"]])
    idiff_tuned = float(np.quantile(crit, 0.99))
    flips = {k: np.array([flip_mean(x, ref) for x in v]) for k, v in px.items()}
    flip_tuned = float(np.quantile(flips["tune"], 0.99))
    res: dict[str, object] = {"sets": {k: len(v) for k, v in images.items()}, "idiff_tuned_fail": idiff_tuned, "flip_tuned": flip_tuned}
    lum = np.array([0.2126, 0.7152, 0.0722])
    res["mean_bias"] = {k: float(np.mean([(x @ lum).mean() for x in v]) / (ref @ lum).mean() - 1) for k, v in px.items()}
    rows = {}
    rows["idiff, Blender thresholds (--fail 0.016 --failpercent 1)"] = {k: sum(idiff_fails(exe, f, reference, fail=0.016, failpercent=1.0) for f in v) for k, v in images.items()}
    rows[f"idiff, tuned (--fail {idiff_tuned:.3g} --failpercent 1)"] = {k: sum(idiff_fails(exe, f, reference, fail=idiff_tuned, failpercent=1.0) for f in v) for k, v in images.items()}
    rows[f"FLIP mean error > {flip_tuned:.4g} (tuned)"] = {k: int(np.sum(v > flip_tuned)) for k, v in flips.items()}
    rows["Mitsuba 3 rule (z-test, Šidák, >= 99.75% of pixels)"] = {k: sum(mitsuba_rule(x, _SPP * _PER_RUN, ref, ref_var) for x in v) for k, v in px.items()}
    ese = _ese_rows(tune, evals, conds, reference)
    res["ese_check_verdicts"] = ese["ese_check_verdicts"]
    res["rows"] = {**rows, **ese["ese_rows"]}
    return res


def _ese_rows(tune, evals, conds, reference: Path) -> dict[str, object]:
    verdicts = {k: [_check_verdict(s, reference) for s in sets] for k, sets in (("tune", tune), ("unbiased", evals), *((k, v) for k, v in conds.items() if k != "unbiased"))}
    rows = {
        "ese check (defaults), 16 x 4 spp: biased": {k: sum(v_ == "biased" for v_ in v) for k, v in verdicts.items()},
        "ese check (defaults), 16 x 4 spp: not unbiased (biased or inconclusive)": {k: sum(v_ != "unbiased" for v_ in v) for k, v in verdicts.items()},
    }
    return {"ese_rows": rows, "ese_check_verdicts": {k: {u: v.count(u) for u in sorted(set(v))} for k, v in verdicts.items()}}


def _table(res: dict[str, object]) -> str:
    n = res["sets"]
    bias = res["mean_bias"]
    head = (f"| gate (64 spp per CI run) | false alarms, unbiased (held-out {n['unbiased']}) | false alarms, tuning set ({n['tune']}) "
            f"| caught: max_depth 6 ({bias['depth6']:+.1%} image mean, {n['depth6']}) | caught: max_depth 4 ({bias['depth4']:+.1%}, {n['depth4']}) |")
    lines = [head, "|---|---|---|---|---|"]
    for name, r in res["rows"].items():
        lines.append(f"| {name} | {r['unbiased']}/{n['unbiased']} | {r['tune']}/{n['tune']} | {r['depth6']}/{n['depth6']} | {r['depth4']}/{n['depth4']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=Path("/work/data/peers"))
    p.add_argument("--quick", action="store_true", help="a smoke run with few sets")
    p.add_argument("--render-only", action="store_true")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--only-ese", action="store_true", help="rerun only ese check, keeping the other gates' counts from results.json")
    a = p.parse_args(argv)
    data = a.data / ("quick" if a.quick else "full")
    t0 = time.time()
    dirs = render_all(data, quick=a.quick, workers=a.workers)
    if a.render_only:
        return 0
    prev = json.loads((data / "results.json").read_text()) if a.only_ese and (data / "results.json").is_file() else None
    res = evaluate(dirs, data / "reference" / "reference.exr", data / "images64", previous=prev)
    (data / "results.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    import platform

    print(f"Mitsuba Cornell box 64x64, reference 4096 spp (max_depth 8); {platform.node()} {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d', time.gmtime())}, {time.time() - t0:.0f} s\n")
    print(_table(res))
    print(f"\nese check verdicts: {res['ese_check_verdicts']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
