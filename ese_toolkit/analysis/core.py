"""``analyze()``: from a reference and many short renders to every number of the method.

The pipeline streams: each render is read, turned into an error image, reduced
to its MSE and radial power average, and folded into mergeable float64
accumulators (:class:`ese_toolkit.stats.Moments`); no more than a chunk of
renders is in memory at once. With an external reference it is one pass;
without one, a first pass computes the renders' mean image, which then serves
as the reference ("reference-less" mode).

Estimators (named again in ``summary.json``):

- ``MSE_n = mean over pixels (and channels in RGB mode) of e_n^2``;
- ``E[MSE] = mean_n MSE_n`` (the poster's estimate "C"), with a confidence
  interval from :func:`ese_toolkit.stats.expected_mse_interval`;
- ``RMSE = sqrt(E[MSE])``, ``s = std_n(sqrt(MSE_n))`` (N-1);
- mean and standard-deviation (N-1) images of the renders, per channel;
- ``SDpp = sqrt(mean_n e_n^2)`` per pixel;
- power spectra, radial averages and the ensemble bands
  (:mod:`ese_toolkit.spectra`, :mod:`ese_toolkit.ensemble`).

Time normalisation multiplies every ``e_n`` by ``sqrt(mean render time)``;
as all of the above are quadratic (or root-quadratic) in ``e``, it is applied
exactly after the pass.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._validate import check_borders, check_choice, check_image, check_probability
from ..color import COLOR_MODES, LUMINANCE, RELATIVE_FORMS, error_image, to_scalar
from .._json import jsonable
from .._progress import progress_callback
from ..errors import EseError, InputError, ReadError
from .layout import resolve_layout
from .read import Item, Skip, first_reasons, items_and_reference, load_item, probe_shape, read_reference, refuse_input_folder, validate_pixels
from ..spectra import _full_from_streaming, _streaming_terms
from ..stats import INTERVAL_METHODS, Interval, Moments, expected_mse_interval

__all__ = ["Analysis", "analyze", "load", "SkipWarning"]


#: Provenance keys of the run's :class:`~ese_toolkit.analysis.read.Layout` (issue 11).
_LAYOUT_KEYS = ("reference_layer", "reference_channels", "quantity", "compression", "pixel_type", "lossy_storage", "default_name")


class SkipWarning(UserWarning):
    """A render was left out; the message names it and says why."""


# --------------------------------------------------------------------------- items




@dataclass(frozen=True)
class _Chunk:
    items: tuple[Item, ...]








# ------------------------------------------------------------------ accumulators


class _Sum:
    """Count and float64 sum of equally shaped arrays (merged by addition)."""

    __slots__ = ("n", "total")

    def __init__(self) -> None:
        self.n = 0
        self.total: np.ndarray | None = None

    def add(self, x: np.ndarray) -> None:
        if self.total is None:
            self.total = np.array(x, dtype=np.float64)
        else:
            self.total += x
        self.n += 1

    def merge(self, other: _Sum) -> None:
        if other.n == 0:
            return
        self.total = other.total.copy() if self.total is None else self.total + other.total
        self.n += other.n

    @property
    def mean(self) -> np.ndarray:
        return self.total / self.n


class _Shifted:
    """Per-chunk pixel moments as sums about the chunk's first render, then :class:`Moments`.

    ``d = x - K``; ``mean = K + sum(d) / n``; ``M2 = sum(d^2) - sum(d)^2 / n``.
    Shifting by a sample keeps the subtraction benign (the shifted-data
    algorithm, Chan et al. 1983) at a third of Welford's per-sample cost.
    """

    __slots__ = ("n", "k", "s", "q", "tmp")

    def __init__(self) -> None:
        self.n = 0
        self.k = self.s = self.q = self.tmp = None

    def add(self, x: np.ndarray) -> None:
        if self.k is None:
            self.k = np.array(x, dtype=np.float64)
            self.s = np.zeros_like(self.k)
            self.q = np.zeros_like(self.k)
            self.tmp = np.empty_like(self.k)
        else:
            np.subtract(x, self.k, out=self.tmp)
            self.s += self.tmp
            np.multiply(self.tmp, self.tmp, out=self.tmp)
            self.q += self.tmp
        self.n += 1

    def moments(self) -> Moments:
        m = Moments()
        if self.n:
            m.n = self.n
            m.mean = self.k + self.s / self.n
            m.m2 = np.maximum(self.q - self.s * self.s / self.n, 0.0)
        return m


@dataclass
class _ChunkResult:
    index: list[int] = field(default_factory=list)
    name: list[str] = field(default_factory=list)
    mse: list[float] = field(default_factory=list)
    radial: list[np.ndarray] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    spp: list[float] = field(default_factory=list)
    skipped: list[tuple[int, str, str]] = field(default_factory=list)
    pixels: Moments = field(default_factory=Moments)
    err2: _Sum = field(default_factory=_Sum)
    power: _Sum = field(default_factory=_Sum)


def _merge(acc: _ChunkResult, r: _ChunkResult) -> None:
    """Fold ``r`` into ``acc`` (lists concatenated, accumulators merged)."""
    acc.index += r.index
    acc.name += r.name
    acc.mse += r.mse
    acc.radial += r.radial
    acc.time_s += r.time_s
    acc.spp += r.spp
    acc.skipped += r.skipped
    acc.pixels.merge(r.pixels)
    acc.err2.merge(r.err2)
    acc.power.merge(r.power)


def _fold(results: Iterable[_ChunkResult]) -> _ChunkResult:
    acc = _ChunkResult()
    for r in results:
        _merge(acc, r)
    return acc


def _to_arrays(r: _ChunkResult, chunk: _Chunk) -> dict[str, np.ndarray]:
    """A chunk result as plain arrays for the cache (positions relative to the chunk)."""
    first = chunk.items[0].index
    d: dict[str, np.ndarray] = {
        "local": np.asarray([i - first for i in r.index], dtype=np.int64),
        "mse": np.asarray(r.mse, dtype=np.float64),
        "time_s": np.asarray(r.time_s, dtype=np.float64),
        "spp": np.asarray(r.spp, dtype=np.float64),
        "skipped_local": np.asarray([i - first for i, _, _ in r.skipped], dtype=np.int64),
        "skipped_reason": np.asarray([w for _, _, w in r.skipped], dtype=str),
    }
    if r.radial:
        d["radial"] = np.vstack(r.radial)
    for key, acc in (("err2", r.err2), ("power", r.power)):
        d[f"{key}_n"] = np.asarray(acc.n)
        if acc.n:
            d[f"{key}_total"] = acc.total
    d["pixels_n"] = np.asarray(r.pixels.n)
    if r.pixels.n:
        d["pixels_mean"], d["pixels_m2"] = r.pixels.mean, r.pixels.m2
    return d


def _from_arrays(d: dict[str, np.ndarray] | None, chunk: _Chunk) -> _ChunkResult | None:
    if d is None:
        return None
    try:
        r = _ChunkResult()
        items = chunk.items
        r.index = [items[int(i)].index for i in d["local"]]
        r.name = [items[int(i)].name for i in d["local"]]
        r.mse = [float(x) for x in d["mse"]]
        r.radial = list(d["radial"]) if "radial" in d else []
        r.time_s = [float(x) for x in d["time_s"]]
        r.spp = [float(x) for x in d["spp"]]
        r.skipped = [(items[int(i)].index, items[int(i)].name, str(w)) for i, w in zip(d["skipped_local"], d["skipped_reason"])]
        for key, acc in (("err2", r.err2), ("power", r.power)):
            acc.n = int(d[f"{key}_n"])
            acc.total = d[f"{key}_total"] if acc.n else None
        r.pixels = Moments.from_dict({"n": d["pixels_n"], "mean": d.get("pixels_mean"), "m2": d.get("pixels_m2")})
    except (KeyError, IndexError, ValueError):
        return None
    if not (len(r.mse) == len(r.radial) == len(r.time_s) == len(r.spp)) or len(r.mse) not in (0, len(r.index)):
        return None
    return r


# ----------------------------------------------------------------- per render


def _scalar(px: np.ndarray, color: str) -> np.ndarray:
    """:func:`ese_toolkit.color.to_scalar` without the float64 copy of all channels."""
    if color == "luminance" and px.shape[-1] >= 3:
        y = np.multiply(px[..., 0], LUMINANCE[0], dtype=np.float64)
        y += np.multiply(px[..., 1], LUMINANCE[1], dtype=np.float64)
        y += np.multiply(px[..., 2], LUMINANCE[2], dtype=np.float64)
        return y[..., None]
    return to_scalar(px, color)


# --------------------------------------------------------------------- chunks


def _mean_chunk(chunk: _Chunk, *, layer, channels, shape, n_channels) -> _ChunkResult:
    """Pass 1 (reference-less): accumulate the renders' pixel moments."""
    res = _ChunkResult()
    pixels = _Shifted()
    for it in chunk.items:
        try:
            px, _, _ = load_item(it, layer=layer, channels=channels)
            validate_pixels(px, shape, n_channels)
        except Skip as s:
            res.skipped.append((it.index, it.name, str(s)))
            continue
        res.index.append(it.index)
        res.name.append(it.name)
        pixels.add(px)
    res.pixels = pixels.moments()
    return res


def _error_chunk(
    chunk: _Chunk,
    *,
    layer,
    channels,
    shape,
    n_channels,
    ref_scalar: np.ndarray,
    color: str,
    relative: str | None,
    convention: str,
    accumulate_pixels: bool,
) -> _ChunkResult:
    """Pass 2: per-render MSE and radial average; error and power accumulators."""
    res = _ChunkResult()
    pixels = _Shifted()
    form = RELATIVE_FORMS[relative][1] if relative else None
    for it in chunk.items:
        try:
            px, t, spp = load_item(it, layer=layer, channels=channels)
            validate_pixels(px, shape, n_channels)
        except Skip as s:
            res.skipped.append((it.index, it.name, str(s)))
            continue
        e = _scalar(px, color) - ref_scalar
        if form is not None:
            e = form(e, ref_scalar)
        p, radial = _streaming_terms(e, convention)
        e2 = np.square(e, out=e)
        res.index.append(it.index)
        res.name.append(it.name)
        res.mse.append(float(e2.mean()))
        res.radial.append(radial)
        res.time_s.append(np.nan if t is None else float(t))
        res.spp.append(np.nan if spp is None else float(spp))
        if accumulate_pixels:
            pixels.add(px)
        res.err2.add(e2)
        res.power.add(p)
    res.pixels = pixels.moments()
    return res


_STAGES: dict[str, Callable[..., _ChunkResult]] = {"mean": _mean_chunk, "error": _error_chunk}


def _run_task(task: tuple[tuple[_Chunk, ...], bool], *, stage: str, **state: Any) -> _ChunkResult | list[_ChunkResult]:
    """One task: several chunks, reduced one by one; folded into one result when asked."""
    chunks, fold = task
    out = [_STAGES[stage](c, **state) for c in chunks]
    return _fold(out) if fold else out

# ------------------------------------------------------------------------ result


@dataclass
class Analysis:
    """The result of :func:`analyze`: every number of the method for one render set.

    Attributes are those of the toolkit's public interface: ``n``, ``width``,
    ``height``, ``files`` (used renders, input order), ``skipped`` (``[(name,
    reason)]``), ``mse`` (per render), ``expected_mse`` (an
    :class:`~ese_toolkit.stats.Interval`), ``rmse``, ``rmse_sd``,
    ``frequencies``, ``radial`` (``N x K``), ``ese`` (a DataFrame with
    ``band, lo, hi, n, frequency, power``), ``mean_image``, ``std_image``,
    ``sdpp_image``; plus ``power_image`` (mean 2D spectrum, DC at
    ``[0, 0]`` for ``normalized``, centred for ``paper``), ``time_s`` and
    ``spp`` per render (NaN where unknown), ``examples`` (error images of the
    lowest-, median- and highest-MSE renders) and ``options`` (provenance).
    """

    n: int
    width: int
    height: int
    files: list[str]
    skipped: list[tuple[str, str]]
    mse: np.ndarray
    expected_mse: Interval
    rmse: float
    rmse_sd: float
    frequencies: np.ndarray
    radial: np.ndarray
    ese: Any
    mean_image: np.ndarray
    std_image: np.ndarray
    sdpp_image: np.ndarray
    power_image: np.ndarray
    time_s: np.ndarray
    spp: np.ndarray
    options: dict[str, Any]
    examples: dict[str, np.ndarray] = field(default_factory=dict)

    # Convenience -------------------------------------------------------------
    @property
    def name(self) -> str:
        """A label for plots and tables (``options['name']``, else the input folder's name)."""
        o = self.options
        return str(o.get("name") or o.get("default_name") or Path(str(o.get("input", "renders"))).name or "renders")

    @property
    def mean_time_s(self) -> float | None:
        t = self.time_s[np.isfinite(self.time_s)] if self.time_s.size else self.time_s
        return float(t.mean()) if t.size == self.n and self.n else None

    @property
    def mean_spp(self) -> float | None:
        s = self.spp[np.isfinite(self.spp)] if self.spp.size else self.spp
        return float(s.mean()) if s.size == self.n and self.n else None

    @property
    def caption(self) -> str:
        """The paper's caption form: ``NAME (RMSE: x, s: y, t: SPPxSECs)``."""
        t = ""
        if self.mean_spp is not None or self.mean_time_s is not None:
            spp = f"{self.mean_spp:g}" if self.mean_spp is not None else "?"
            sec = f"{self.mean_time_s:.3g}s" if self.mean_time_s is not None else "?"
            t = f", t: {spp}x{sec}"
        return f"{self.name} (RMSE: {self.rmse:.3g}, s: {self.rmse_sd:.3g}{t})"

    def band(self, label: str) -> np.ndarray:
        """Power of one ensemble band (``"90-100"``, ``"mean"``), one value per frequency."""
        rows = self.ese[self.ese["band"] == label]
        if rows.empty:
            raise InputError(f"no band {label!r}; the bands are {', '.join(dict.fromkeys(self.ese['band']))}")
        return rows["power"].to_numpy()

    def proxy_prediction(self, k: float | np.ndarray) -> Interval | list[Interval]:
        """Expected MSE of the proxy with ``k`` times the budget: ``E / k`` (unbiased algorithms)."""
        ks = np.atleast_1d(np.asarray(k, dtype=float))
        out = [self.expected_mse.scaled(1.0 / kk) for kk in ks]
        return out[0] if np.ndim(k) == 0 else out

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``."""
        o = self.options
        d: dict[str, Any] = {
            "n_renders": self.n,
            "n_skipped": len(self.skipped),
            "skipped": [{"file": f, "reason": r} for f, r in self.skipped],
            "width": self.width,
            "height": self.height,
            "reference": o.get("reference"),
            "convention": o.get("convention"),
            "color": o.get("color"),
            "relative": o.get("relative"),
            "time_normalized": o.get("time_normalized"),
            "expected_mse": self.expected_mse.to_dict(),
            "rmse": self.rmse,
            "rmse_sd": self.rmse_sd,
        }
        if self.mean_time_s is not None:
            d["time_s"] = self.mean_time_s
        if self.mean_spp is not None:
            d["spp"] = self.mean_spp
        d["caption"] = self.caption
        d["estimators"] = {
            "mse": "MSE_n = mean over pixels" + (" and RGB channels" if o.get("color") == "rgb" else "") + " of e_n^2",
            "error": o.get("error_form"),
            "expected_mse": "E[MSE] = mean_n MSE_n (Celarek et al. 2019, estimate C); interval: " + self.expected_mse.method,
            "rmse": "sqrt(E[MSE])",
            "rmse_sd": "s = std_n(sqrt(MSE_n)), N-1 denominator",
            "sdpp": "SDpp = sqrt(mean_n e_n^2) per pixel, against the reference",
            "std_image": "per-pixel sample standard deviation of the renders (N-1)",
            "spectrum": o.get("convention_description"),
            "ese": "renders sorted by MSE (stable); band a-b holds sorted indices floor(aN/100)..floor(bN/100)-1; curve = mean radial average",
        }
        d["borders"] = list(o.get("borders", ()))
        d["provenance"] = {k: o.get(k) for k in ("input", "toolkit_version", "date", "layer", "channels", "interval_method", "time_scale", "name")}
        d["provenance"].update({k: o.get(k) for k in _LAYOUT_KEYS})
        return d

    # Persistence -------------------------------------------------------------
    def save(self, out_dir: str | PathLike, *, plots: bool = True, report: bool = True) -> Path:
        """Write what ``ese analyze`` writes into ``out_dir``; returns the folder.

        Files: ``summary.json``, ``renders.csv`` (file, mse, rmse, time_s,
        spp), ``ese.csv`` (band, lo, hi, n, frequency, power), ``radial.npz``
        (``frequency`` K, ``radial`` N x K, ``files`` N, ``mse`` N: the
        per-render radial averages in input order), ``mean.exr``, ``std.exr``,
        ``sdpp.exr``, ``spectrum.exr`` (mean 2D power, DC centred), the error
        images ``error_lowest|median|highest.exr``, plots and ``report.html``.
        """
        import pandas as pd

        from ..io import write_exr

        out = Path(out_dir)
        refuse_input_folder(out, self.options)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(jsonable(self.summary()), indent=2) + "\n")
        table = pd.DataFrame({"file": self.files, "mse": self.mse, "rmse": np.sqrt(self.mse)})
        if np.isfinite(self.time_s).any():
            table["time_s"] = self.time_s
        if np.isfinite(self.spp).any():
            table["spp"] = self.spp
        table.to_csv(out / "renders.csv", index=False)
        self.ese.to_csv(out / "ese.csv", index=False)
        np.savez_compressed(
            out / "radial.npz",
            frequency=self.frequencies,
            radial=self.radial,
            files=np.array(self.files, dtype=str),
            mse=self.mse,
            convention=np.array(self.options.get("convention", "")),
        )
        write_exr(out / "mean.exr", self.mean_image)
        write_exr(out / "std.exr", self.std_image)
        write_exr(out / "sdpp.exr", self.sdpp_image)
        spec = self.power_image if self.options.get("convention") == "paper" else np.fft.fftshift(self.power_image)
        write_exr(out / "spectrum.exr", spec)
        for k, img in self.examples.items():
            write_exr(out / f"error_{k}.exr", img)
        (out / "options.json").write_text(json.dumps(jsonable(self.options), indent=2) + "\n")
        if plots:
            from ..plots import save_analysis_plots

            save_analysis_plots(self, out)
        if report:
            from ..report import write_report

            write_report([self], out / "report.html", assets=out)
        return out






# ---------------------------------------------------------------------- analyze










#: Chunks per group: a Dask task reduces a group and ships back one set of accumulators.
_GROUP = 4
#: Seconds between compactions of the cache into its prefix entry.
_CHECKPOINT_S = 20.0
#: Cache size (bytes) above which chunk entries are compacted into a prefix.
#: Below it every chunk keeps its own entry, so a file inserted anywhere only
#: costs its chunk; above it the cache holds one merged set of accumulators
#: plus the chunks not yet folded in (4000 renders of 4 megapixels would
#: otherwise need about 100 GB).
_CACHE_BUDGET = 1 << 30


def _open_cache(cache_dir: Any, fresh: bool, items: Sequence[Item], info: dict[str, Any]):
    """The :class:`~ese_toolkit.cache.ChunkCache`, or ``None`` (no folder, or array input)."""
    if cache_dir is None or items[0].path is None:
        return None
    from ..cache import ChunkCache

    folder = Path(cache_dir)
    refuse_input_folder(folder, info, what="cache folder", hint="choose another cache folder (or --out, or --no-cache)")
    return ChunkCache(folder, fresh=fresh)


def _identities(items: Sequence[Item], cache: Any) -> list[Any] | None:
    """``[name, image hash, sidecar hash]`` per item (what a cache key depends on)."""
    if cache is None:
        return None
    from ..cache import file_hashes
    from ..io.metadata import sidecar_path

    paths = [it.path for it in items]
    sides = [sidecar_path(p) for p in paths]
    hashes, index = file_hashes([*paths, *sides], index=cache.read_index())
    cache.remember(index)
    n = len(paths)
    return [[it.name, hashes[i], hashes[n + i]] for i, it in enumerate(items)]


def _key_options(stage: str, state: dict[str, Any]) -> dict[str, Any]:
    import hashlib

    opts: dict[str, Any] = {"stage": stage, "toolkit": __version__}
    for k, v in state.items():
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            opts[k] = [list(a.shape), str(a.dtype), hashlib.sha256(a.tobytes()).hexdigest()]
        else:
            opts[k] = list(v) if isinstance(v, tuple) else v
    return opts


def _run_pass(
    stage: str,
    chunks: Sequence[_Chunk],
    state: dict[str, Any],
    *,
    workers: int | None,
    dask: Any,
    cache: Any,
    idents: list[Any] | None,
    progress: Any,
    description: str,
) -> tuple[_ChunkResult, dict[str, int]]:
    """Reduce every chunk of one pass, from the cache where possible; merged in a fixed order.

    The merge tree depends only on the chunks: chunk results fold into
    groups of :data:`_GROUP` consecutive chunks, groups fold into the total,
    always in order. A Dask task reduces one group (or a run of uncached
    chunks of it) with the same code, so every backend gives the same bits.
    """
    from ..cache import chunk_key
    from ..parallel import map_chunks

    keys: list[str | None] = [None] * len(chunks)
    if cache is not None:
        opts = _key_options(stage, state)
        keys = [chunk_key(opts, [idents[it.index] for it in c.items]) for c in chunks]
    # A stored prefix (whole groups, merged in order) that still matches the chunks.
    start, total, reused = 0, _ChunkResult(), 0
    got = cache.load_prefix(stage) if cache is not None else None
    if got is not None:
        pkeys, arrays = got
        m = len(pkeys)
        if m and m % _GROUP == 0 and pkeys == keys[:m]:
            r = _from_arrays(arrays, _prefix_chunk(chunks, m))
            if r is not None:
                start, total = m, r
                reused = sum(len(c.items) for c in chunks[:m])
    cached = [k is not None and cache.has(k) for k in keys]
    remote = dask is not None
    plan: list[tuple[int, list[tuple[str, tuple[int, ...], bool]]]] = []
    tasks: list[tuple[tuple[_Chunk, ...], bool]] = []
    sizes: list[int] = []
    for g0 in range(start, len(chunks), _GROUP):
        group = range(g0, min(len(chunks), g0 + _GROUP))
        steps: list[tuple[str, tuple[int, ...], bool]] = []
        run: list[int] = []

        def flush() -> None:
            if not run:
                return
            units = [tuple(run)] if remote else [(ci,) for ci in run]
            for u in units:
                fold = remote and cache is None and len(u) == len(group)
                steps.append(("task", u, fold))
                tasks.append((tuple(chunks[ci] for ci in u), fold))
                sizes.append(sum(len(chunks[ci].items) for ci in u))
            run.clear()

        for ci in group:
            if cached[ci]:
                flush()
                steps.append(("cache", (ci,), False))
            else:
                run.append(ci)
        flush()
        plan.append((group.stop, steps))

    advance, close = progress_callback(progress, sum(len(c.items) for c in chunks), description)
    if advance and reused:
        advance(reused)
    outputs = map_chunks(_run_task, tasks, state={**state, "stage": stage}, workers=workers, dask=dask, progress=advance, sizes=sizes)
    last_checkpoint = time.monotonic()
    # The prefix never takes the group of the last chunk: that is the chunk
    # renders appended later change.
    full_groups = (len(chunks) - 1) // _GROUP * _GROUP
    try:
        for done, steps in plan:
            acc = _ChunkResult()
            for kind, unit, fold in steps:
                if kind == "cache":
                    ci = unit[0]
                    r = _from_arrays(cache.load(keys[ci]), chunks[ci])
                    if r is None:  # damaged entry: compute it here
                        r = _STAGES[stage](chunks[ci], **state)
                        cache.save(keys[ci], _to_arrays(r, chunks[ci]))
                    else:
                        reused += len(chunks[ci].items)
                    if advance:
                        advance(len(chunks[ci].items))
                    _merge(acc, r)
                    continue
                out = next(outputs)
                for ci, r in zip(unit, [out] if fold else out):
                    if cache is not None:
                        cache.save(keys[ci], _to_arrays(r, chunks[ci]))
                    _merge(acc, r)
            _merge(total, acc)
            # Compact whole groups into the prefix entry now and then, and at
            # the end, when one entry per chunk would exceed the budget.
            if (
                cache is not None
                and done % _GROUP == 0
                and done <= full_groups
                and _accumulator_bytes(total) * len(chunks) > _CACHE_BUDGET
                and (done == full_groups or time.monotonic() - last_checkpoint > _CHECKPOINT_S)
            ):
                cache.save_prefix(stage, keys[:done], _to_arrays(total, _prefix_chunk(chunks, done)))
                last_checkpoint = time.monotonic()
    finally:
        outputs.close()
        close()
    return total, {"reused": reused, "total": sum(len(c.items) for c in chunks)}


def _accumulator_bytes(r: _ChunkResult) -> int:
    """Bytes of the image-sized accumulators of one result (what a cache entry costs)."""
    arrays = [r.pixels.mean, r.pixels.m2, getattr(r.err2, "total", None), getattr(r.power, "total", None)]
    return sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))


def _prefix_chunk(chunks: Sequence[_Chunk], m: int) -> _Chunk:
    """The first ``m`` chunks as one (the items a prefix entry covers)."""
    return _Chunk(tuple(it for c in chunks[:m] for it in c.items))


def analyze(
    renders: Any,
    reference: Any = None,
    *,
    convention: str = "normalized",
    color: str = "luminance",
    relative: bool | str = False,
    time_normalize: bool | None = None,
    borders: Sequence[float] = (10, 20, 50, 80, 90),
    confidence: float = 0.95,
    interval: str = "bootstrap-t",
    workers: int | None = None,
    dask: Any = None,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    reference_layer: str | None = None,
    reference_channels: Sequence[str] | None = None,
    name: str | None = None,
    examples: bool = True,
    progress: Any = False,
    warn: bool = True,
    cache_dir: str | PathLike | None = None,
    fresh: bool = False,
) -> Analysis:
    """Analyse a set of short independent renders against a reference.

    Parameters
    ----------
    renders
        A folder (its image files, sorted by name; a folder holding
        ``reference.exr`` and ``renders/`` is read as ``ese render`` wrote
        it), a glob pattern, a list of paths, or an iterable of ``H x W`` /
        ``H x W x C`` arrays.
    reference
        A path or an array; ``None``: the reference found beside the
        renders, else the mean of the renders (two passes).
    convention
        ``"normalized"`` or ``"paper"`` (see :mod:`ese_toolkit.spectra`).
    color
        ``"luminance"`` (``Y = 0.212671 R + 0.715160 G + 0.072169 B``) or ``"rgb"``.
    relative
        ``False``; ``True`` for the paper's ``e / (Y_ref + 1e-3)``; or a key of
        :data:`ese_toolkit.color.RELATIVE_FORMS`.
    time_normalize
        Multiply errors by ``sqrt(mean render time)``; ``None``: when every
        render's time is known.
    borders
        Percentile borders of the ensemble bands.
    confidence
        Coverage of the ``E[MSE]`` interval.
    interval
        Interval method, a key of :data:`ese_toolkit.stats.INTERVAL_METHODS`.
    workers
        Local processes; ``None``: all cores; 1: in this process. The result
        does not depend on it (chunks and their merge order are fixed by the
        file names, see :mod:`ese_toolkit.parallel`).
    dask
        ``None``; ``"local"`` (a ``LocalCluster`` of ``workers`` processes,
        one thread each, closed afterwards); ``"tcp://host:port"`` (an
        existing scheduler; its workers need ese-toolkit and the files on a
        shared path); or a ``distributed.Client``. Needs the ``dask`` extra.
    layer, channels
        What to read from each render (see :func:`ese_toolkit.io.read_image`);
        resolved once on the first render that has them, then read exactly
        from every file (a render that differs is skipped with its reason).
        Default: the reference's channels, else the first render's default
        layer. In luminance mode the channels are R,G,B or one channel.
    reference_layer, reference_channels
        What to read from the reference; default: the renders' choice, else
        the reference's only R,G,B layer (see
        :func:`ese_toolkit.analysis.layout.resolve_layout`).
    name
        Label for plots and tables; default: the renderer and integrator from
        the metadata, else ``parent/child`` of the renders' folder.
    examples
        Keep the error images of the lowest-, median- and highest-MSE renders.
    progress
        Show a progress bar (``True``), or a callable receiving advances.
    warn
        Emit one :class:`SkipWarning` per skipped render.
    cache_dir
        Keep each chunk's result in this folder as it is computed (see
        :mod:`ese_toolkit.cache`): a rerun after an interruption, or after
        renders were added, computes only what is missing, and gives the
        same numbers as a run without the cache. ``None``: no cache.
        Ignored for array input. ``options["cache"]`` says how many renders
        were reused.
    fresh
        Ignore what ``cache_dir`` holds (and overwrite it).

    Returns
    -------
    Analysis

    Raises
    ------
    InputError
        Missing or empty input, an unusable reference, or fewer than 2 usable renders.

    References
    ----------
    .. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error
       of Light Transport Algorithms. CGF 38(4), EGSR 2019.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = analyze([rng.normal(1, 0.5, (16, 16)) for _ in range(50)], np.ones((16, 16)))
    >>> r.n, round(r.expected_mse.value, 2)
    (50, 0.25)
    """
    from ..spectra import CONVENTIONS, radial_frequencies

    check_choice("convention", convention, CONVENTIONS)
    check_choice("color", color, COLOR_MODES)
    check_choice("interval", interval, INTERVAL_METHODS)
    confidence = check_probability("confidence", confidence)
    borders = check_borders(borders)
    if relative is True:
        rel: str | None = "paper"
    elif relative is False or relative is None:
        rel = None
    else:
        rel = check_choice("relative", relative, RELATIVE_FORMS)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1):
        raise InputError(f"workers must be a positive integer or None; got {workers!r}")
    channels = tuple(channels) if channels is not None else None

    items, reference, info = items_and_reference(renders, reference)
    if len(items) < 2:
        raise InputError(f"need at least 2 renders; got {len(items)}")
    from ..parallel import CHUNK, chunk_bounds, chunked

    names_in = [it.name for it in items]
    bounds = chunk_bounds(names_in) if items[0].path is not None else chunked(len(items), CHUNK)
    chunks = [_Chunk(tuple(items[i] for i in r)) for r in bounds]
    # One layout per run (issue 11): layer and channels resolved once, read explicitly from every file.
    layout = resolve_layout(items, reference, layer=layer, channels=channels, reference_layer=reference_layer,
                            reference_channels=reference_channels, color=color, warn=warn)
    common = layout.render_args
    skipped: dict[int, tuple[str, str]] = {}
    cache = _open_cache(cache_dir, fresh, items, info)
    idents = _identities(items, cache)
    runner = {"workers": workers, "dask": dask, "cache": cache, "idents": idents, "progress": progress}
    cache_stats: dict[str, Any] = {}

    if reference is not None:
        ref_px, ref_label = read_reference(reference, **layout.reference_args)
        shape, n_ch = ref_px.shape[:2], layout.n_channels
    else:
        shape, n_ch = probe_shape(items, **common)[0], layout.n_channels
        ref_label = "mean of the renders"
        state1 = {**common, "shape": tuple(shape), "n_channels": n_ch}
        res1, cache_stats["mean"] = _run_pass("mean", chunks, state1, description="pass 1/2: mean", **runner)
        for i, nm, why in res1.skipped:
            skipped[i] = (nm, why)
        if res1.pixels.n < 2:
            raise InputError(f"need at least 2 usable renders; got {res1.pixels.n} of {len(items)}" + first_reasons(skipped))
        pixels = res1.pixels
        ref_px = pixels.mean
        del res1
    ref_scalar = to_scalar(ref_px, color)

    state = {
        **common,
        "shape": tuple(shape),
        "n_channels": n_ch,
        "ref_scalar": ref_scalar,
        "color": color,
        "relative": rel,
        "convention": convention,
        "accumulate_pixels": reference is not None,
    }
    res, cache_stats["error"] = _run_pass("error", chunks, state, description="analysing" if reference is not None else "pass 2/2: errors", **runner)
    if cache is not None:
        cache.flush()
        cache.prune()
    idx, names, mse, radial, times, spps = res.index, res.name, res.mse, res.radial, res.time_s, res.spp
    if reference is not None:
        pixels = res.pixels
    err2, power = res.err2, res.power
    for i, nm, why in res.skipped:
        skipped.setdefault(i, (nm, why))
    skipped_list = [skipped[i] for i in sorted(skipped)]
    if len(mse) < 2:
        raise InputError(f"need at least 2 usable renders; got {len(mse)} of {len(items)}" + first_reasons(skipped))
    if warn:
        for nm, why in skipped_list:
            warnings.warn(f"skipped {nm}: {why}", SkipWarning, stacklevel=2)

    mse_a = np.asarray(mse)
    times_a, spp_a = np.asarray(times), np.asarray(spps)
    times_known = bool(np.all(np.isfinite(times_a)) and np.all(times_a > 0))
    if time_normalize is None:
        time_normalize = times_known
    if time_normalize and not times_known:
        raise InputError("time normalisation needs every render's time (EXR header, sidecar or file name); some are unknown")
    scale = float(times_a.mean()) if time_normalize else 1.0
    mse_a = mse_a * scale
    radial_a = np.vstack(radial) * scale
    freqs = radial_frequencies(shape[0], shape[1], convention=convention)
    from ..ensemble import ensemble_bands

    interval_res = expected_mse_interval(mse_a, confidence=confidence, method=interval)
    q = "Y" if layout.quantity == "luminance" else layout.quantity if "," not in layout.quantity else f"({layout.quantity})"
    error_desc = f"e_n = {q}(render_n) - {q}(reference)" + (" with Y the Rec. 709 luminance of R,G,B" if layout.quantity == "luminance" else "")
    if rel:
        error_desc += f", relative: {RELATIVE_FORMS[rel][0]} with d the difference and r the reference"
    if time_normalize:
        error_desc += f", times sqrt(mean render time) = sqrt({scale:.6g} s)"
    options = {
        **{k: v for k, v in info.items()},
        "name": name,
        "reference": ref_label,
        "convention": convention,
        "convention_description": CONVENTIONS[convention].description,
        "color": color,
        "relative": rel or False,
        "time_normalized": bool(time_normalize),
        "time_scale": scale,
        "error_form": error_desc,
        "borders": list(borders),
        "confidence": confidence,
        "interval_method": interval,
        **layout.to_dict(),
        "toolkit_version": __version__,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "n_inputs": len(items),
    }
    if cache is not None:
        last = cache_stats["error"]
        options["cache"] = {"dir": str(cache.folder), "reused": last["reused"], "total": last["total"], "fresh": bool(fresh)}
    result = Analysis(
        n=len(mse_a),
        width=int(shape[1]),
        height=int(shape[0]),
        files=names,
        skipped=skipped_list,
        mse=mse_a,
        expected_mse=interval_res,
        rmse=math.sqrt(interval_res.value),
        rmse_sd=float(np.std(np.sqrt(mse_a), ddof=1)),
        frequencies=freqs,
        radial=radial_a,
        ese=ensemble_bands(mse_a, radial_a, freqs, borders=borders),
        mean_image=pixels.mean,
        std_image=pixels.std,
        sdpp_image=np.sqrt(err2.mean * scale),
        power_image=_full_from_streaming(power.mean, int(shape[1]), convention) * scale,
        time_s=times_a,
        spp=spp_a,
        options=options,
    )
    if examples:
        result.examples.update(_examples(result, items, idx, state, math.sqrt(scale)))
    return result




def _examples(result: Analysis, items: Sequence[Item], idx: list[int], state: dict[str, Any], scale: float) -> dict[str, np.ndarray]:
    """Error images of the lowest-, median- and highest-MSE renders (read again)."""
    order = np.argsort(result.mse, kind="stable")
    picks = {"lowest": order[0], "median": order[len(order) // 2], "highest": order[-1]}
    out = {}
    for key, k in picks.items():
        it = items[idx[k]]
        try:
            px, _, _ = load_item(it, layer=state["layer"], channels=state["channels"])
        except Skip:
            continue
        out[key] = error_image(px, state["ref_scalar"], color=state["color"], relative=state["relative"], scale=scale)
    return out


# -------------------------------------------------------------------------- load


def load(path: str | PathLike) -> Analysis:
    """Read an analysis saved by :meth:`Analysis.save` (or ``ese analyze``).

    Raises
    ------
    InputError
        When ``path`` is not a saved analysis folder.
    """
    import pandas as pd

    from ..io import read_image

    d = Path(path)
    if not (d / "summary.json").is_file() or not (d / "radial.npz").is_file():
        raise InputError(f"{d} is not a saved analysis (no summary.json and radial.npz)")
    try:
        s = json.loads((d / "summary.json").read_text())
        options = json.loads((d / "options.json").read_text()) if (d / "options.json").is_file() else {}
        table = pd.read_csv(d / "renders.csv")
        npz = np.load(d / "radial.npz")
        ese_df = pd.read_csv(d / "ese.csv")
        imgs = {k: read_image(d / f"{k}.exr").pixels.astype(np.float64) for k in ("mean", "std", "sdpp", "spectrum")}
    except (OSError, ValueError, KeyError, EseError) as exc:
        raise InputError(f"{d} holds a damaged analysis: {exc}") from None
    em = s["expected_mse"]
    spec = imgs["spectrum"][:, :, 0]
    if s.get("convention") != "paper":
        spec = np.fft.ifftshift(spec)
    ex = {}
    for k in ("lowest", "median", "highest"):
        f = d / f"error_{k}.exr"
        if f.is_file():
            ex[k] = read_image(f).pixels.astype(np.float64)
    n = int(s["n_renders"])
    nan = np.full(n, np.nan)
    return Analysis(
        n=n,
        width=int(s["width"]),
        height=int(s["height"]),
        files=[str(x) for x in table["file"]],
        skipped=[(x["file"], x["reason"]) for x in s.get("skipped", [])],
        mse=table["mse"].to_numpy(dtype=float),
        expected_mse=Interval(**{k: (v if v is not None else float("nan")) for k, v in em.items()}),
        rmse=float(s["rmse"]),
        rmse_sd=float(s["rmse_sd"]),
        frequencies=npz["frequency"],
        radial=npz["radial"],
        ese=ese_df,
        mean_image=imgs["mean"],
        std_image=imgs["std"],
        sdpp_image=imgs["sdpp"],
        power_image=spec,
        time_s=table["time_s"].to_numpy(dtype=float) if "time_s" in table else nan,
        spp=table["spp"].to_numpy(dtype=float) if "spp" in table else nan.copy(),
        options={**options, "loaded_from": str(d)},
        examples=ex,
    )
