"""Independent short renders and a reference from Mitsuba 3, as a folder `ese analyze` reads.

:func:`render_mitsuba` renders ``runs`` independent images of one scene with one
integrator at ``spp`` samples per pixel, each with its own seed, in parallel
worker processes (one render thread each), and a high-spp reference averaged
from chunks with distinct seeds. It writes::

    out/reference.exr
    out/renders/<integrator>_0000.exr, <integrator>_0000.json, ...
    out/mitsuba.json            (the settings, for reproducibility)

Every render is a float32 RGB EXR with header attributes ``ese_time_s`` and
``ese_spp``, and a sidecar ``<stem>.json`` with ``time_s`` and ``spp``.

Notes
-----
*Reconstruction filter.* The box filter is the default: each sample lands in
exactly one pixel, so the pixels of one render are independent and a path
tracer's error spectrum is flat. Mitsuba's default Gaussian filter splats each
sample over neighbouring pixels, which correlates them and tilts the error
power spectrum towards low frequencies -- an artefact of the film, not of the
light-transport algorithm. ``rfilter="scene"`` keeps the scene's filter.

*Seeds.* In the scalar variants Mitsuba seeds pixel ``i`` of block ``b`` with
``seed * W * H + b * 32**2 + i``, so when the film is not a multiple of the
block size (e.g. 48 x 48 or 16 x 16) consecutive seeds reuse sampler seeds at
other pixels. (We measured no correlation from this in the Cornell box, but
independence should not rest on that.) Run ``k`` therefore gets the Mitsuba
seed ``(seed + k) * m`` with ``m`` large enough that no sampler seed is used
twice; the reference's chunks count down from the top of the 32-bit range.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019.
.. [2] W. Jakob et al. Mitsuba 3 renderer, https://mitsuba-renderer.org, 2022.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .._progress import progress_bar
from .._validate import check_choice, check_positive_int
from ..errors import InputError
from .mitsuba_scene import BLOCK, DEFAULT_SIZE, INTEGRATORS, RFILTERS, default_variant, import_mitsuba, load_scene, mitsuba_available, quiet_logger

__all__ = [
    "INTEGRATORS",
    "RFILTERS",
    "DEFAULT_SIZE",
    "render_mitsuba",
    "mitsuba_available",
    "default_variant",
]

_log = logging.getLogger(__name__)

# --------------------------------------------------------------------------- worker processes

_WORKER: dict[str, Any] = {}


def _worker_init(variant: str, spec: dict[str, Any]) -> None:
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(variant)
    dr.set_thread_count(1)
    quiet_logger(mi)
    _WORKER["scene"] = load_scene(mi, spec)
    _WORKER["mi"] = mi
    if variant.startswith(("llvm", "cuda")):  # compile the kernels outside the timed renders
        _render(0, 1)


def _render(mi_seed: int, spp: int) -> tuple[np.ndarray, float]:
    mi = _WORKER["mi"]
    t0 = time.perf_counter()
    img = mi.render(_WORKER["scene"], seed=int(mi_seed), spp=int(spp))
    a = np.array(img, dtype=np.float32)
    dt = time.perf_counter() - t0
    if a.ndim == 2:
        a = a[:, :, None]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[:, :, :3]), dt


def _pool(workers: int, variant: str, spec: dict[str, Any]) -> Any:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init, initargs=(variant, spec)
    )


def _bounded_map(pool: Any, fn: Callable[..., Any], jobs: list[tuple[Any, ...]], limit: int) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, result)`` as jobs finish, with at most ``limit`` in flight."""
    from concurrent.futures import FIRST_COMPLETED, wait

    pending: dict[Any, int] = {}
    it = iter(enumerate(jobs))
    try:
        for i, args in it:
            pending[pool.submit(fn, *args)] = i
            if len(pending) >= limit:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                i = pending.pop(f)
                yield i, f.result()
                nxt = next(it, None)
                if nxt is not None:
                    pending[pool.submit(fn, *nxt[1])] = nxt[0]
    finally:
        for f in pending:
            f.cancel()


# --------------------------------------------------------------------------- seeds


def _seed_stride(width: int, height: int) -> int:
    """Mitsuba-seed multiplier so that runs' random streams never overlap (see Notes)."""
    p = width * height
    used = 0
    for b in (BLOCK, 1 << max(0, math.ceil(math.log2(max(width, height))))):
        used = max(used, math.ceil(width / b) * math.ceil(height / b) * b * b)
    return max(1, math.ceil(used / p))


def _seed_top(width: int, height: int, stride: int) -> int:
    """The largest seed index whose streams stay inside 32 bits."""
    return (2**32 - 1) // (stride * max(width * height, 4)) - 1


# --------------------------------------------------------------------------- progress




# --------------------------------------------------------------------------- output folder


def _prepare_out(out: Path, *, overwrite: bool) -> Path:
    renders = out / "renders"
    if out.exists() and not out.is_dir():
        raise InputError(f"--out must be a folder; {out} is a file")
    existing = [p for p in renders.iterdir()] if renders.is_dir() else []
    if (existing or (out / "reference.exr").exists()) and not overwrite:
        raise InputError(
            f"{out} already holds renders ({len(existing)} files in {renders}); "
            "choose another --out or pass --overwrite to replace them"
        )
    renders.mkdir(parents=True, exist_ok=True)
    for p in existing:
        if p.is_file() and p.suffix.lower() in (".exr", ".json"):
            p.unlink()
    return renders


def _write(path: Path, pixels: np.ndarray, attributes: dict[str, Any]) -> None:
    from ..io import write_exr

    tmp = path.with_name(path.name + ".part")
    write_exr(tmp, pixels, attributes=attributes)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- the entry point


def render_mitsuba(out: str | PathLike, *, scene: str | PathLike = "cbox", integrator: str = "path", max_depth: int = 8, runs: int = 32,
                   spp: int = 1, width: int | None = None, height: int | None = None, seed: int = 0, reference_spp: int | None = None,
                   reference: str | PathLike | None = None, variant: str | None = None, rfilter: str = "box", workers: int | None = None,
                   progress: bool = True, overwrite: bool = False) -> Path:
    """Render independent short runs and a reference with Mitsuba 3 into ``out``.

    Parameters
    ----------
    out
        Output folder; gets ``reference.exr``, ``renders/`` and ``mitsuba.json``.
    scene
        ``"cbox"`` for Mitsuba's built-in Cornell box (``mi.cornell_box()``),
        or the path of a Mitsuba 3 XML scene (its integrator is replaced).
    integrator
        One of :data:`INTEGRATORS`: ``path`` (unidirectional path tracing with
        next-event estimation), ``ptracer`` (particle tracing from the lights),
        ``volpath`` (volumetric path tracer), ``direct`` (direct light only).
    max_depth
        Longest path, in Mitsuba's convention (``-1``: unlimited). Ignored by ``direct``.
    runs
        Number of independent renders.
    spp
        Samples per pixel of each render (for ``ptracer``: light paths per pixel of the film).
    width, height
        Film size; ``None`` keeps the scene's (``cbox``: 64 x 64).
    seed
        Run ``k`` uses seed index ``seed + k``; the same seed gives the same images.
    reference_spp
        Samples per pixel of the reference, rendered in chunks with distinct
        seeds and averaged; ``None``: ``max(4096, 256 * spp)``. The reference's
        own noise raises every MSE by about ``spp / reference_spp`` relative.
    reference
        An existing reference image to copy instead of rendering one.
    variant
        Mitsuba variant; ``None``: ``llvm_ad_rgb`` when its LLVM library works
        here, else ``scalar_rgb``.
    rfilter
        ``"box"`` (default: independent pixels, see Notes) or ``"scene"``.
    workers
        Worker processes, one render thread each; ``None``: all cores.
    progress
        Show progress bars (only on a terminal).
    overwrite
        Replace the renders of an existing output folder.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    MissingDependencyError
        Mitsuba 3 is not installed.
    InputError
        Bad options, an occupied output folder, or a reference of another size.

    Notes
    -----
    See the module docstring on the box filter and on seeding; the method is Celarek et al. 2019 (the module's References).
    """
    check_choice("integrator", integrator, INTEGRATORS)
    check_choice("rfilter", rfilter, RFILTERS)
    runs, spp, seed, reference_spp = _check_counts(runs, spp, max_depth, seed, reference_spp)
    width, height, workers = (None if v is None else check_positive_int(k, v) for k, v in (("width", width), ("height", height), ("workers", workers)))
    scene_text, ref_path = _scene_and_reference(scene, reference)

    mi = import_mitsuba()
    variant = _checked_variant(mi, variant)
    if scene_text == "cbox":
        width = width or (height or DEFAULT_SIZE)
        height = height or width
    ref_pixels = None if ref_path is None else _given_reference(ref_path, width, height)

    spec = {"scene": scene_text, "integrator": integrator, "max_depth": int(max_depth), "width": width, "height": height, "rfilter": rfilter}
    meta = _provenance(mi, variant, spec, runs=runs, spp=spp, seed=seed, ref_path=ref_path, reference_spp=reference_spp)
    _render_all(Path(out), meta, spec, variant=variant, runs=runs, spp=spp, seed=seed, reference_spp=reference_spp, ref_path=ref_path,
                ref_pixels=ref_pixels, workers=workers, progress=progress, overwrite=overwrite)
    return Path(out)


def _render_all(out: Path, meta: dict[str, Any], spec: dict[str, Any], *, variant: str, runs: int, spp: int, seed: int, reference_spp: int,
                ref_path: Path | None, ref_pixels: Any, workers: int | None, progress: bool, overwrite: bool) -> None:
    """The renders, then the reference (rendered in seed chunks above the runs', or the given one), and ``mitsuba.json``."""
    integrator, width, height = spec["integrator"], spec["width"], spec["height"]
    renders_dir = _prepare_out(out, overwrite=overwrite)
    n_chunks, chunk_spp = (0, 0) if ref_path is not None else _chunks(reference_spp, width, height, workers)
    n_workers = workers or os.cpu_count() or 1
    n_workers = max(1, min(n_workers, runs + n_chunks))
    _log.debug("rendering with variant %s on %d workers", variant, n_workers)
    with _pool(n_workers, variant, spec) as pool, progress_bar(progress) as bar:
        size, times = _render_runs(
            pool, bar, renders_dir, integrator=integrator, variant=variant, seed=seed, runs=runs, spp=spp,
            size=(height, width) if width and height else None, n_workers=n_workers, ref_pixels=ref_pixels, ref_path=ref_path,
        )
        h, w = size
        stride, top = _seed_layout(seed, runs, n_chunks, w, h)
        meta["width"], meta["height"] = int(w), int(h)
        meta["mitsuba_seeds"] = [(seed + k) * stride for k in range(runs)]
        meta["mean_time_s"] = float(np.mean(times))

        meta.update(_reference_stage(
            pool, bar, out, ref_path=ref_path, ref_pixels=ref_pixels, reference_spp=reference_spp, n_chunks=n_chunks,
            chunk_spp=chunk_spp, top=top, stride=stride, size=(h, w), n_workers=n_workers, integrator=integrator, variant=variant,
        ))
    (out / "mitsuba.json").write_text(json.dumps(meta, indent=2) + "\n")


def _provenance(mi: Any, variant: str, spec: dict[str, Any], *, runs: int, spp: int, seed: int, ref_path: Path | None, reference_spp: int) -> dict[str, Any]:
    """The start of ``mitsuba.json``: renderer, variant, scene spec, runs and the reference's source."""
    return {
        "renderer": "mitsuba",
        "mitsuba_version": getattr(mi, "__version__", "?"),
        "variant": variant,
        **spec,
        "runs": runs,
        "spp": spp,
        "seed": seed,
        "reference": str(ref_path) if ref_path is not None else None,
        "reference_spp": None if ref_path is not None else reference_spp,
    }


def _seed_layout(seed: int, runs: int, n_chunks: int, w: int, h: int) -> tuple[int, int]:
    """``(stride, top)`` of the Mitsuba seeds for a ``w x h`` film (module notes); ``InputError`` when the runs would reach the reference's."""
    stride = _seed_stride(w, h)
    top = _seed_top(w, h, stride)
    if seed + runs - 1 >= top - max(n_chunks, 1):
        raise InputError(f"seed + runs must stay below {top - max(n_chunks, 1)} for a {w} x {h} film; got {seed + runs}")
    return stride, top


def _checked_variant(mi: Any, variant: str | None) -> str:
    """``variant``, or :func:`default_variant` for ``None``; ``InputError`` when Mitsuba lacks it."""
    if variant is None:
        return default_variant()
    if variant not in mi.variants():
        raise InputError(f"variant must be one of {', '.join(mi.variants())}; got {variant!r}")
    return variant


def _given_reference(ref_path: Path, width: int | None, height: int | None) -> np.ndarray:
    """The pixels of a given reference, which must have the renders' size when it is known."""
    from ..io import read_image

    ref_pixels = read_image(ref_path).pixels
    if width is not None and height is not None and ref_pixels.shape[:2] != (height, width):
        raise InputError(f"the reference {ref_path} is {ref_pixels.shape[1]} x {ref_pixels.shape[0]}; the renders will be {width} x {height}")
    return ref_pixels


def _check_counts(runs: int, spp: int, max_depth: int, seed: int, reference_spp: int | None) -> tuple[int, int, int, int]:
    """The run count, spp, seed and reference spp (default ``max(4096, 256 spp)``), checked."""
    runs = check_positive_int("runs", runs)
    spp = check_positive_int("spp", spp)
    if isinstance(max_depth, bool) or not isinstance(max_depth, (int, np.integer)) or (max_depth < 1 and max_depth != -1):
        raise InputError(f"max_depth must be an integer >= 1, or -1 for unlimited; got {max_depth!r}")
    seed = check_positive_int("seed", seed, minimum=0)
    reference_spp = check_positive_int("reference_spp", max(4096, 256 * spp) if reference_spp is None else reference_spp)
    return runs, spp, seed, reference_spp


def _scene_and_reference(scene: str | PathLike, reference: str | PathLike | None) -> tuple[str, Path | None]:
    """``"cbox"`` or the resolved XML path, and the given reference's path (both must exist)."""
    scene_text = str(scene)
    if scene_text != "cbox":
        sp = Path(scene_text)
        if not sp.is_file():
            raise InputError(f"scene must be 'cbox' or a Mitsuba XML file; {scene_text!r} does not exist")
        scene_text = str(sp.resolve())
    ref_path = None
    if reference is not None:
        ref_path = Path(reference)
        if not ref_path.is_file():
            raise InputError(f"no such reference file: {ref_path}")
    return scene_text, ref_path


def _render_runs(pool, bar, renders_dir: Path, *, integrator: str, variant: str, seed: int, runs: int, spp: int,
                 size: tuple[int, int] | None, n_workers: int, ref_pixels: np.ndarray | None, ref_path: Path | None) -> tuple[tuple[int, int], list[float]]:
    """Render the ``runs`` short renders in the pool and write each with its sidecar; returns the film size and the times."""
    from ..io import write_sidecar

    task = bar.add_task(f"{integrator} x{runs} @ {spp} spp", total=runs)
    times = [0.0] * runs
    for k, (img, dt) in _bounded_map(pool, _render_job, _run_jobs(seed, runs, spp, size), 4 * n_workers):
        if size is None:  # an XML scene of unknown size: learn it from the first render
            size = img.shape[:2]
        if img.shape[:2] != size:
            raise InputError(f"render {k} is {img.shape[1]} x {img.shape[0]}, expected {size[1]} x {size[0]}")
        if ref_pixels is not None and ref_pixels.shape[:2] != img.shape[:2]:
            raise InputError(
                f"the reference {ref_path} is {ref_pixels.shape[1]} x {ref_pixels.shape[0]}; "
                f"the renders are {img.shape[1]} x {img.shape[0]}"
            )
        path = renders_dir / f"{integrator}_{k:04d}.exr"
        _write(path, img, {"ese_time_s": float(dt), "ese_spp": spp, "ese_seed": seed + k,
                           "ese_integrator": integrator, "ese_variant": variant})
        write_sidecar(path, time_s=dt, spp=spp)
        times[k] = dt
        bar.advance(task)
    return size, times


def _reference_stage(pool, bar, out: Path, *, ref_path: Path | None, ref_pixels: np.ndarray | None, reference_spp: int, n_chunks: int,
                     chunk_spp: int, top: int, stride: int, size: tuple[int, int], n_workers: int, integrator: str, variant: str) -> dict[str, Any]:
    """Copy the given reference, or render it in chunks with distinct seeds and average them; returns what ``mitsuba.json`` records."""
    if ref_path is not None:
        if ref_path.suffix.lower() == ".exr":
            dest = out / "reference.exr"
            if not (dest.exists() and dest.samefile(ref_path)):
                shutil.copyfile(ref_path, dest)
        else:
            _write(out / "reference.exr", ref_pixels, {"ese_source": str(ref_path)})
        return {}
    h, w = size
    rtask = bar.add_task(f"reference @ {reference_spp} spp", total=n_chunks)
    jobs = [((top - c) * stride, min(chunk_spp, reference_spp - c * chunk_spp)) for c in range(n_chunks)]
    mean = np.zeros((h, w, 3), dtype=np.float64)
    done_spp = 0
    t_ref = 0.0
    for c, (img, dt) in _bounded_map(pool, _render, jobs, 2 * n_workers):
        s_c = jobs[c][1]
        done_spp += s_c
        mean += (img.astype(np.float64) - mean) * (s_c / done_spp)
        t_ref += dt
        bar.advance(rtask)
    _write(out / "reference.exr", mean.astype(np.float32),
           {"ese_spp": reference_spp, "ese_time_s": t_ref, "ese_integrator": integrator, "ese_variant": variant})
    return {"reference_time_s": t_ref, "reference_mitsuba_seeds": [j[0] for j in jobs]}


def _run_jobs(seed: int, runs: int, spp: int, size: tuple[int, int] | None) -> list[tuple[int, int, int, int]]:
    h, w = size if size is not None else (0, 0)
    return [(seed + k, spp, w, h) for k in range(runs)]


def _render_job(index: int, spp: int, width: int, height: int) -> tuple[np.ndarray, float]:
    """Render seed index ``index``; the stride is computed from the film size the worker sees."""
    if not (width and height):
        film = _WORKER["scene"].sensors()[0].film()
        width, height = (int(v) for v in film.crop_size())
    return _render(index * _seed_stride(width, height), spp)


def _chunks(reference_spp: int, width: int | None, height: int | None, workers: int | None) -> tuple[int, int]:
    """Number and spp of the reference's chunks: about 2**20 samples each, at least 4 per worker."""
    p = (width or 256) * (height or 256)
    n_workers = workers or os.cpu_count() or 1
    per = max(1, min(2**20 // p, math.ceil(reference_spp / (4 * n_workers))))
    per = min(per, reference_spp)
    return math.ceil(reference_spp / per), per
