"""Rendering and caching for ``calibrate_suite.py``: references with their variance, seed sets, depth cuts.

Cached under ``--cache`` (default ``benchmarks/out/suite``, not committed)::

    <scene>/ref.npz      rgb (float32 film mean at REF_SPP), std_y (per-sample std of luminance), spp
    <scene>/set<s>.npy   RUNS x H x W x 3 float32, seeds 1 + RUNS * s + k
    <scene>/cut.npy      the same at the scene's depth_cut, seeds 1 + RUNS * SEED_SETS + k

The reference is one ``mi.render`` at :data:`REF_SPP` through Mitsuba's
``moment`` integrator (its float32 film sums every sample, as a renderer's
committed reference would), or for the large scene :data:`REF_CHUNKS`
chunks whose film sums are added in float32. The variance image is the
``moment`` AOV: ``E[Y^2] - E[Y]^2`` of the per-sample luminance ``Y``
(Mitsuba's XYZ ``Y`` has the toolkit's Rec. 709 weights).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from suite_scenes import RUNS, SCENES, scene_dict, spp_for

__all__ = ["REF_SPP", "SEED_SETS", "REF_CHUNKS", "jobs_for", "run_job", "store", "load"]

#: Samples per pixel of every reference.
REF_SPP = 16384
#: Independent seed sets per scene.
SEED_SETS = 3
#: Chunks of the reference for films over 64x64 (added in float32).
REF_CHUNKS = 8

_W: dict[str, Any] = {}


def _mi() -> Any:
    if "mi" not in _W:
        import drjit as dr
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        dr.set_thread_count(1)
        mi.set_log_level(mi.LogLevel.Error)
        _W["mi"] = mi
    return _W["mi"]


def _scene(name: str, depth: int | None, moment: bool) -> Any:
    key = (name, depth, moment)
    if key not in _W:
        mi = _mi()
        _W[key] = mi.load_dict(scene_dict(mi, SCENES[name], max_depth=depth, moment=moment))
    return _W[key]


def jobs_for(name: str, cache: Path, *, sets: int = SEED_SETS, cut: bool = True) -> list[tuple[str, str, int]]:
    """The missing ``(scene, kind, index)`` jobs of one scene."""
    d = cache / name
    out = []
    if not (d / "ref.npz").exists():
        n = REF_CHUNKS if SCENES[name].size > 64 else 1
        out += [(name, "ref", c) for c in range(n)]
    out += [(name, "set", s) for s in range(sets) if not (d / f"set{s}.npy").exists()]
    if cut and SCENES[name].depth_cut is not None and not (d / "cut.npy").exists():
        out.append((name, "cut", 0))
    return out


def _top_seed(size: int) -> int:
    return (2**32 - 1) // (size * size) - 1


def run_job(name: str, kind: str, index: int) -> tuple[str, str, int, Any, float]:
    """Render one job in this process; returns it with its arrays and the seconds it took."""
    mi = _mi()
    sc = SCENES[name]
    t0 = time.perf_counter()
    if kind == "ref":
        chunks = REF_CHUNKS if sc.size > 64 else 1
        spp = REF_SPP // chunks
        a = np.array(mi.render(_scene(name, None, True), seed=_top_seed(sc.size) - index, spp=spp), dtype=np.float32)
        res: Any = (a[..., :3], a[..., 4], a[..., 7], spp)  # film rgb, nested.Y, m2_nested.Y
    else:
        depth = sc.depth_cut if kind == "cut" else None
        first = 1 + RUNS * (SEED_SETS if kind == "cut" else index)
        s = _scene(name, depth, False)
        res = np.stack([np.array(mi.render(s, seed=first + k, spp=spp_for(sc.size)), dtype=np.float32)[..., :3] for k in range(RUNS)])
    return name, kind, index, res, time.perf_counter() - t0


def store(cache: Path, name: str, kind: str, index: int, res: Any, pending_refs: dict[str, list]) -> bool:
    """Write a finished job; reference chunks are held until all have come, then summed in float32."""
    d = cache / name
    d.mkdir(parents=True, exist_ok=True)
    if kind != "ref":
        fn = d / (f"set{index}.npy" if kind == "set" else "cut.npy")
        np.save(fn.with_suffix(".part.npy"), res)
        fn.with_suffix(".part.npy").replace(fn)
        return True
    parts = pending_refs.setdefault(name, [])
    parts.append(res)
    if len(parts) < (REF_CHUNKS if SCENES[name].size > 64 else 1):
        return False
    rgb, y, m2 = (np.zeros(parts[0][0].shape, np.float32), np.zeros(parts[0][1].shape, np.float32), np.zeros(parts[0][2].shape, np.float32))
    total = 0
    for c_rgb, c_y, c_m2, spp in parts:  # film sums added in float32
        rgb += c_rgb * np.float32(spp)
        y += c_y * np.float32(spp)
        m2 += c_m2 * np.float32(spp)
        total += spp
    rgb, y, m2 = rgb / np.float32(total), y / np.float32(total), m2 / np.float32(total)
    var = np.maximum(m2.astype(np.float64) - y.astype(np.float64) ** 2, 0.0)
    np.savez(d / "ref.part.npz", rgb=rgb, std_y=np.sqrt(var).astype(np.float32), spp=total)
    (d / "ref.part.npz").replace(d / "ref.npz")
    del pending_refs[name]
    return True


def load(cache: Path, name: str) -> dict[str, Any]:
    """The cached arrays of one scene (``ref``, ``std``, ``sets``, ``cut``: None when missing)."""
    d = cache / name
    z = np.load(d / "ref.npz")
    sets = [np.load(d / f"set{s}.npy") for s in range(SEED_SETS) if (d / f"set{s}.npy").exists()]
    cut = np.load(d / "cut.npy") if (d / "cut.npy").exists() else None
    return {"ref": z["rgb"], "std": z["std_y"], "ref_spp": int(z["spp"]), "sets": sets, "cut": cut}
