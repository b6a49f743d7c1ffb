"""Inputs that are not what they seem: the numbers before and after (docs/inputs.md, issue 21 section 3).

Two scenes, each N renders and a reference:

- ``gauss``: a linear reference uniform in [0.05, 0.6], Gaussian noise sigma 0.05 (clipped to [0, 1]);
- ``toy is``: the toy renderer's ``is`` algorithm at 16 spp, scaled by 0.5 (its values can exceed 1, and are clipped by 8 bits).

For each: E[MSE] of the float EXR renders; of the same renders written as
8-bit sRGB PNGs by OpenImageIO's colour management and read back with
``input_transfer="srgb"`` (and, as before the fix, their codes taken as
linear); the Cauchy-Schwarz quantisation bound ``2 sqrt(E) q + q^2`` with
``q = 2.275 x 0.5/255`` (the sRGB EOTF's slope at 1 times half a code); the
share of pixels clipped by 8 bits. Then the reference copied into the render
folder: E[MSE] now, and what counting it as a render gave (N/(N+1) of it).

Run: ``python benchmarks/bench_inputs.py [--n 20] [--size 32]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import platform
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ese_toolkit.analysis import analyze
from ese_toolkit.io import write_exr
from ese_toolkit.render.toy import reference, render

Q = 2.4 / 1.055 * 0.5 / 255


def _png(x: np.ndarray, path: Path) -> float:
    """Write ``x`` as an 8-bit sRGB PNG with OpenImageIO's colorconvert; the share of samples clipped to [0, 1]."""
    import OpenImageIO as oiio

    h, w, c = x.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, "float"))
    buf.set_pixels(oiio.ROI(), np.ascontiguousarray(x, np.float32))
    enc = oiio.ImageBufAlgo.colorconvert(buf, "lin_rec709_scene", "srgb_rec709_scene")
    enc.set_write_format(oiio.UINT8)
    if not enc.write(str(path)):
        raise RuntimeError(enc.geterror())
    return float(np.mean((x < 0) | (x > 1)))


def _scene(name: str, n: int, size: int, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    if name == "gauss":
        ref = rng.uniform(0.05, 0.6, (size, size, 3))
        return ref, [np.clip(ref + rng.normal(0, 0.05, ref.shape), 0, 1) for _ in range(n)]
    ref = 0.5 * reference(size, size)
    return ref, [0.5 * render("is", width=size, height=size, spp=16, seed=1000 + k) for k in range(n)]


def _row(name: str, n: int, size: int, root: Path) -> list[str]:
    ref, renders = _scene(name, n, size, np.random.default_rng(21))
    d = root / name
    (d / "exr").mkdir(parents=True)
    (d / "png").mkdir()
    write_exr(d / "ref.exr", ref)
    clipped = []
    for i, x in enumerate(renders):
        write_exr(d / "exr" / f"r{i:03d}.exr", x)
        clipped.append(_png(x, d / "png" / f"r{i:03d}.png"))
    opts = {"workers": 1, "examples": False}
    e = analyze(d / "exr", d / "ref.exr", **opts).expected_mse.value
    s = analyze(d / "png", d / "ref.exr", input_transfer="srgb", **opts).expected_mse.value
    raw = analyze(d / "png", d / "ref.exr", input_transfer="linear", **opts).expected_mse.value
    bound = 2 * np.sqrt(e) * Q + Q * Q
    shutil.copy(d / "ref.exr", d / "exr" / "reference.exr")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inside = analyze(d / "exr", d / "ref.exr", **opts)
    return [name, f"{e:.6g}", f"{s:.6g}", f"{s / e:.4f}", f"{abs(s - e) / bound:.3f}", f"{raw / e:.3g}", f"{np.mean(clipped):.2%}",
            f"{inside.expected_mse.value:.6g}", f"{e * n / (n + 1):.6g}", f"{len(inside.skipped)}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--size", type=int, default=32)
    a = ap.parse_args()
    print(f"# bench_inputs: N = {a.n} renders of {a.size}x{a.size}; {platform.machine()}, Python {platform.python_version()}, {dt.date.today()}")
    head = ["scene", "E[MSE] EXR", "E[MSE] PNG srgb", "PNG/EXR", "abs diff / bound", "raw codes/EXR", "clipped",
            "E[MSE] ref inside", "old (ref as a render)", "skipped"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("gauss", "toy is"):
            print("| " + " | ".join(_row(name, a.n, a.size, Path(tmp))) + " |")


if __name__ == "__main__":
    main()
