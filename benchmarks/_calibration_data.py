"""Seeded render sets with exact (or high-spp) references for calibrating the gates.

Shared by ``benchmarks/calibrate_gates.py`` (check) and the compare
engineer's rows. Every generator takes ``(n, rng)`` and returns
``(renders, reference)``: an ``n x H x W`` float64 array (or a list of file
paths) and the reference (an ``H x W`` array or a path). Pixel estimators
are unbiased unless the name says otherwise; their references are exact.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["emitter", "SHAPE", "PIXELS", "pixel_set", "region_set", "toy_set", "file_sets", "mitsuba_sets", "luxcore_sets", "MITSUBA_CACHE", "LUXCORE"]

SHAPE = (32, 32)
MITSUBA_CACHE = Path("/work/data/mitsuba_calib")
LUXCORE = Path("/work/data/luxcore")
_FIREFLY_MEAN = math.log(21.0)  # E[1 / (u + 0.05)], u ~ U(0, 1)


def _exponential(rng, size):
    return rng.exponential(1.0, size), 1.0


def _poisson(rng, size):
    return rng.poisson(2.0, size) / 2.0, 1.0


def _zero_inflated(rng, size):
    return rng.binomial(2, 0.1, size) / 0.2, 1.0


def _fireflies(rng, size):
    u = rng.random((4, *size))
    return (1.0 / (u + 0.05)).mean(axis=0), _FIREFLY_MEAN


def _gaussian(rng, size):
    return rng.normal(1.0, 0.3, size), 1.0


#: Name -> ``f(rng, size) -> (values, exact mean)``: one unbiased pixel estimate per element.
PIXELS: dict[str, Callable] = {
    "exponential": _exponential,
    "poisson": _poisson,
    "zero_inflated": _zero_inflated,
    "fireflies": _fireflies,
    "gaussian": _gaussian,
}


def pixel_set(kind: str, n: int, rng: np.random.Generator, *, shape=SHAPE, scale: float = 1.0):
    """``n`` renders of i.i.d. pixels of ``kind`` (times ``scale``: 1.03 is a 3% bias) and the exact reference."""
    x, mean = PIXELS[kind](rng, (n, *shape))
    return x * scale, np.full(shape, mean)


def region_set(n: int, rng: np.random.Generator, *, shape=(64, 64), value: float = 4.0, truth: float = 5.0):
    """Poisson(2)/2 noise with a 3x3 emitter every render shows at ``value`` where the reference has ``truth``."""
    x = rng.poisson(2.0, (n, *shape)) / 2.0
    ref = np.ones(shape)
    i, j = rng.integers(0, shape[0] - 3), rng.integers(0, shape[1] - 3)
    x[:, i : i + 3, j : j + 3] = value
    ref[i : i + 3, j : j + 3] = truth
    return x, ref


def toy_set(algorithm: str, n: int, rng: np.random.Generator, *, shape=SHAPE, spp: int = 16):
    """``n`` renders of the toy integrator ``algorithm`` (``pt``, ``is``, ``pt-clamp``) and its exact reference."""
    from ese_toolkit.render import toy

    h, w = shape
    base = int(rng.integers(0, 2**30))
    renders = np.stack([toy.render(algorithm, width=w, height=h, spp=spp, seed=toy.run_seed(base, k)) for k in range(n)])
    return renders, toy.reference(w, h)


def file_sets(folder: Path, n: int) -> tuple[list[list[Path]], Path]:
    """Disjoint sets of ``n`` renders from ``folder/renders`` and ``folder/reference.exr``."""
    files = sorted((folder / "renders").glob("*.exr"))
    return [files[i : i + n] for i in range(0, len(files) - n + 1, n)], folder / "reference.exr"


def mitsuba_sets(name: str, n: int, *, cache: Path = MITSUBA_CACHE) -> tuple[list[list[Path]], Path] | None:
    """Sets of ``n`` cached Mitsuba renders (``path_spp1``, ``path_spp4``, ``depth4_spp1``); None when absent."""
    folder = cache / name
    if not (folder / "reference.exr").is_file():
        return None
    sets, ref = file_sets(folder, n)
    return (sets, ref) if sets else None


def luxcore_sets(*, root: Path = LUXCORE) -> dict[str, list[Path]]:
    """``{"unbiased": [folders], "clamped": [folders]}`` of the LuxCore 4-spp sets (empty lists when absent)."""
    if not root.is_dir():
        return {"unbiased": [], "clamped": []}
    unb = sorted(p for p in root.glob("unbiased_*") if p.name != "unbiased_16spp" and (p / "renders").is_dir())
    cl = sorted(p for p in root.glob("clamped*") if (p / "renders").is_dir())
    return {"unbiased": unb, "clamped": cl}


def emitter(out: Path | None) -> Callable[[str], None]:
    """A line printer for a calibration table that also appends each line to ``out`` as it comes (when given)."""
    stream = out.open("a") if out else None

    def emit(s: str) -> None:
        print(s, flush=True)
        if stream:
            stream.write(s + "\n")
            stream.flush()

    return emit
