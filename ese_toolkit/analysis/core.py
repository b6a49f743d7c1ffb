"""``analyze()``: from a reference and many short renders to every number of the method.

This module is the entry point; the stages live beside it: :mod:`.read`
(items, reference, skip reasons), :mod:`.kernel` (one render), :mod:`.reduce`
(chunks and their accumulators), :mod:`.runner` (a pass, with its cache),
:mod:`.result` (:class:`Analysis`, save), :mod:`.saved` (load).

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

``MSE_n``, ``E[MSE]``, ``RMSE`` and ``s`` are always the plain MSE (what
idiff or imgtool report, averaged over the renders). When every render's time
is known, ``E[MSE] x mean time`` (MSE·s, the inverse efficiency) is reported
under its own name (:attr:`Analysis.mse_x_mean_time`).

Time normalisation (``time_normalize``) multiplies ``e_n`` by
``sqrt(mean render time)`` for the spectra, the ensemble, SDpp and the
example error images only (power in units x s, SDpp in units x sqrt(s)); as
they are quadratic (or root-quadratic) in ``e``, it is applied exactly after
the pass.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import shutil
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import numpy as np

from .. import __version__
from .._validate import check_borders, check_choice, check_probability
from ..color import COLOR_MODES, RELATIVE_FORMS, error_image, to_scalar
from ..errors import InputError
from ..spectra import full_from_streaming
from ..spec import ErrorPass, MeanPass, ReadSpec, read_spec
from ..stats import INTERVAL_METHODS, Moments, expected_mse_interval, rounding_zero
from .kernel import DIGEST_METHOD
from .layout import LayoutWarning, mixed_inputs, resolve_layout
from .crop import with_crop
from .read import SAME_PIXELS, Item, Skip, first_reasons, items_and_reference, load_item, probe_shape, read_reference_image
from .reduce import Chunk, ChunkResult
from .result import Analysis
from .saved import load
from .runner import CrashLedger, identities, open_cache, run_pass

__all__ = ["Analysis", "analyze", "load", "SkipWarning"]


class SkipWarning(UserWarning):
    """A render was left out; the message names it and says why."""


def analyze(
    renders: Any, reference: Any = None, *, read: ReadSpec | None = None,
    convention: str = "normalized", color: str = "luminance", relative: bool | str = False, time_normalize: bool | None = None,
    borders: Sequence[float] = (10, 20, 50, 80, 90), confidence: float = 0.95, interval: str = "bootstrap-t",
    layer: str | None = None, channels: Sequence[str] | None = None,
    reference_layer: str | None = None, reference_channels: Sequence[str] | None = None,
    name: str | None = None, examples: bool = True, progress: Any = False, warn: bool = True,
    workers: int | None = None, dask: Any = None, cache_dir: str | PathLike | None = None, fresh: bool = False,
    input_transfer: str | None = None, crop: Sequence[int] | None = None, riders: Any = None,
) -> Analysis:
    """Analyse a set of short independent renders against a reference (the estimators are in the module's docstring).

    Parameters
    ----------
    renders
        A folder (image files by name, or ``reference.exr`` + ``renders/``), a glob, paths, or ``H x W (x C)`` arrays.
    reference
        A path or an array; ``None``: the one beside the renders, else the renders' mean (two passes).
    read
        What is read (:class:`~ese_toolkit.spec.ReadSpec`: layers, channels, colour, crop, input transfer), or its fields
        as the keywords ``layer``, ``channels``, ``reference_layer``, ``reference_channels``, ``color`` (``"luminance"``,
        Rec. 709 Y, or ``"rgb"``), ``crop`` (``(x, y, w, h)``; not cached) and ``input_transfer``.
    convention, relative
        ``"normalized"`` or ``"paper"`` (:mod:`ese_toolkit.spectra`); ``False``, ``True`` for the paper's
        ``e / (Y_ref + 1e-3)``, or a key of :data:`ese_toolkit.color.RELATIVE_FORMS`.
    time_normalize
        Errors of the spectra, ensemble, SDpp, example images times ``sqrt(mean time)``; ``None``: when every time is known.
    borders, confidence, interval
        Percentile borders of the ensemble bands; coverage and method (:data:`ese_toolkit.stats.INTERVAL_METHODS`) of the ``E[MSE]`` interval.
    workers, dask
        Local processes (``None``: all cores; 1: this process) or Dask (``"local"``, ``"tcp://host:port"``, a Client;
        ``docs/scale.md``). The result does not depend on them.
    name, examples, progress, warn
        Label for plots and tables; keep the lowest-, median- and highest-MSE error images; a progress bar (``True``) or
        a callable; one :class:`SkipWarning` per skipped render.
    cache_dir, fresh
        Keep the passes' state there (:mod:`ese_toolkit.cache`, written at checkpoints): a rerun computes only what is
        missing, with the same numbers (``options["cache"]``); ``fresh`` ignores what it holds. Ignored for arrays.
    riders
        A :class:`~.stages.Riders` (accumulators fed from the error pass's decode; merged results in ``riders.results``).

    Raises
    ------
    InputError
        Missing or empty input, an unusable reference, or fewer than 2 usable renders.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = analyze([rng.normal(1, 0.5, (16, 16)) for _ in range(50)], np.ones((16, 16)))
    >>> r.n, round(r.expected_mse.value, 2)
    (50, 0.25)
    """
    spec = read_spec(read, layer=layer, channels=channels, reference_layer=reference_layer, reference_channels=reference_channels, color=color,
                     crop=crop, input_transfer=input_transfer)
    rel, confidence, borders = _checked(convention, interval, confidence, borders, relative, workers)
    _warm_up(workers, dask)
    items, reference, info = items_and_reference(renders, reference)
    items, cache_dir = with_crop(items, spec.crop), (cache_dir if spec.crop is None else None)  # chunk keys do not hold the region
    if len(items) < 2:
        raise InputError(f"need at least 2 renders; got {len(items)}")
    layout = resolve_layout(items, reference, read=spec, warn=warn)
    cache = open_cache(cache_dir, fresh, items, info)
    runner = {"workers": workers, "dask": dask, "cache": cache, "idents": identities(items, cache), "progress": progress, "ledger": CrashLedger()}
    ref, res, err = _passes(reference, items, _chunks(items), layout, runner, rel=rel, convention=convention, riders=riders)
    if cache is not None:
        cache.prune()
    skipped = _skipped(ref, res, len(items), warn=warn)
    scale, time_normalize = _time_scale(res.time_s, time_normalize)
    options = _options(info, ref, layout, cache, len(items), name=name, convention=convention, rel=rel, time_normalize=time_normalize, scale=scale,
                       color=spec.color, borders=borders, confidence=confidence, interval=interval, fresh=fresh)
    options["mixed"] = _mixed(res, warn=warn)
    pixels = res.pixels if reference is not None else ref.pixels
    result = _result(res, pixels, skipped, ref.shape, scale, options, confidence=confidence, interval=interval, borders=borders, warn=warn)
    if examples:
        result.examples.update(_examples(result, items, res.index, err, math.sqrt(scale)))
    return result


def _options(info: dict[str, Any], ref: _Reference, layout, cache: Any, n_inputs: int, *, name, convention, rel, time_normalize, scale, color,
             borders, confidence, interval, fresh) -> dict[str, Any]:
    """``Analysis.options``: the input, the reference, the method, the layout, provenance and the cache's reuse."""
    options = {
        **info,
        "name": name,
        "reference": ref.label,
        "reference_digest": ref.digest,
        **_method_options(convention, layout.quantity, rel, time_normalize, scale, color=color),
        "borders": list(borders),
        "confidence": confidence,
        "interval_method": interval,
        **layout.to_dict(),
        "digest_method": DIGEST_METHOD,
        "toolkit_version": __version__,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "n_inputs": n_inputs,
    }
    if cache is not None:
        last = ref.cache_stats["error"]
        options["cache"] = {"dir": str(cache.folder), "reused": last["reused"], "total": last["total"], "fresh": bool(fresh)}
    return options


def _passes(reference: Any, items: Sequence[Item], chunks: Sequence[Chunk], layout, runner: dict[str, Any], *, rel: str | None,
            convention: str, riders: Any = None) -> tuple[_Reference, ChunkResult, ErrorPass]:
    """The reference stage (pass 1 without a reference) and the error pass: ``(reference, merged result, error pass)``."""
    color = layout.color
    spill = _spill_folder(items, reference, runner["dask"], color=color, n_channels=layout.n_channels)
    try:
        ref = _reference(reference, items, chunks, runner=runner, layout=layout, spill=spill)
        spec = ErrorPass(**layout.render_args, shape=ref.shape, n_channels=ref.n_channels, ref_scalar=ref.scalar, color=color, relative=rel,
                         convention=convention, accumulate_pixels=reference is not None, reference_digest=ref.digest, spill=spill,
                         **(riders.state() if riders is not None else {}))
        description = "analysing" if reference is not None else "pass 2/2: errors"
        res, ref.cache_stats["error"] = run_pass("error", chunks, spec, description=description, **runner)
        if _all_reference(res):  # a deterministic set: every render has the reference's pixels, so they are renders
            spec = dataclasses.replace(spec, reference_digest=None)
            res, ref.cache_stats["error"] = run_pass("error", chunks, spec, description=description, **runner)
    finally:
        if spill is not None:
            shutil.rmtree(spill, ignore_errors=True)
    if riders is not None:
        riders.take(res)
    return ref, res, spec


def _all_reference(res: ChunkResult) -> bool:
    """Whether the error pass skipped every render, at least two, for having the reference's pixels.

    Such a set is a deterministic renderer's (zero error), not the reference
    copied among the renders: it is analysed with the pixel match off.
    """
    same = [why for _, _, why in res.skipped if why == SAME_PIXELS]
    return not res.mse and len(same) >= 2 and len(same) == len(res.skipped)


def _skipped(ref: _Reference, res: ChunkResult, n_items: int, *, warn: bool) -> list[tuple[str, str]]:
    """The skipped renders of both passes, in input order (one warning each); ``InputError`` below 2 usable renders."""
    for i, nm, why in res.skipped:
        ref.skipped.setdefault(i, (nm, why))
    skipped = [ref.skipped[i] for i in sorted(ref.skipped)]
    if len(res.mse) < 2:
        raise InputError(f"need at least 2 usable renders; got {len(res.mse)} of {n_items}" + first_reasons(ref.skipped))
    if warn:
        for nm, why in skipped:
            warnings.warn(f"skipped {nm}: {why}", SkipWarning, stacklevel=3)
    return skipped


def _mixed(res: ChunkResult, *, warn: bool) -> dict[str, Any] | None:
    """What the used renders mix (formats, spp, known times: :func:`.layout.mixed_inputs`), with one :class:`LayoutWarning`."""
    mixed, note = mixed_inputs(res.name, res.spp, res.time_s)
    if note is not None and warn:
        warnings.warn(note, LayoutWarning, stacklevel=3)
    return mixed


def _checked(convention, interval, confidence, borders, relative, workers):
    """Validated options: ``(relative form or None, confidence, borders)``."""
    from ..spectra import CONVENTIONS

    check_choice("convention", convention, CONVENTIONS)
    check_choice("interval", interval, INTERVAL_METHODS)
    confidence = check_probability("confidence", confidence)
    borders = check_borders(borders)
    if relative is True:
        rel: str | None = "paper"
    elif relative is False or relative is None:
        rel = None
    else:
        rel = check_choice("relative", relative, RELATIVE_FORMS)
    from .stream import check_workers

    check_workers(workers)
    return rel, confidence, borders


def _warm_up(workers: int | None, dask: Any) -> None:
    """Fork the local workers now.

    Nothing is imported in the background: on two cores every second of
    import competes with the workers, and the result imports pandas only
    when its ensemble table is first used (the CLI, which will save the
    table, imports it while the pass runs).
    """
    from ..parallel import start

    if dask is None:
        start(workers)


def _chunks(items: Sequence[Item]) -> list[Chunk]:
    """Chunks fixed by the file names (or by position, for arrays)."""
    from .stream import chunks_of

    return chunks_of(items)


@dataclass
class _Reference:
    """The reference stage's outcome (pass 1 in reference-less mode)."""

    scalar: np.ndarray
    label: str
    shape: tuple[int, int]
    n_channels: int | None
    pixels: Moments | None = None
    skipped: dict[int, tuple[str, str]] = field(default_factory=dict)
    cache_stats: dict[str, Any] = field(default_factory=dict)
    digest: str | None = None


#: Most bytes of scalar images pass 1 of a reference-less run keeps on disk
#: for pass 2 (float64, one or three channels per render); beyond it, or with
#: less than four times that free, pass 2 decodes every file again.
SPILL_BUDGET = 8 << 30


def _spill_folder(items: Sequence[Item], reference: Any, dask: Any, *, color: str, n_channels: int | None) -> str | None:
    """A temporary folder for pass 1's scalar images (reference-less, local runs on files), or ``None``."""
    if reference is not None or dask is not None or not items or items[0].path is None:
        return None
    from ..io import read_header

    try:
        dw = read_header(items[0].path).get("dataWindow")
        h, w = int(dw[1][1] - dw[0][1] + 1), int(dw[1][0] - dw[0][0] + 1)
    except Exception:  # not an EXR, or no data window: pass 2 decodes again
        return None
    need = len(items) * h * w * 8 * COLOR_MODES[color].out_channels(n_channels)
    tmp = tempfile.gettempdir()
    if need > SPILL_BUDGET or need * 4 > shutil.disk_usage(tmp).free:
        return None
    return tempfile.mkdtemp(prefix="ese-scalar-", dir=tmp)


def _reference(reference: Any, items: Sequence[Item], chunks: Sequence[Chunk], *, runner: dict[str, Any], layout,
               spill: str | None = None) -> _Reference:
    """The reference read from its file or array, or the renders' mean (pass 1)."""
    color, common = layout.color, layout.render_args
    if reference is not None:
        got = read_reference_image(reference, **layout.reference_args)
        layout.check_reference_size(got.pixels.shape, got.label)
        return _Reference(to_scalar(got.pixels, color), got.label, tuple(got.pixels.shape[:2]), layout.n_channels, digest=got.digest)
    shape, n_ch = probe_shape(items, **common)[0], layout.n_channels
    out = _Reference(np.empty(0), "mean of the renders", tuple(shape), n_ch)
    spec = MeanPass(**common, shape=tuple(shape), n_channels=n_ch, spill=spill, spill_color=color)
    res1, out.cache_stats["mean"] = run_pass("mean", chunks, spec, description="pass 1/2: mean", **runner)
    for i, nm, why in res1.skipped:
        out.skipped[i] = (nm, why)
    if res1.pixels.n < 2:
        raise InputError(f"need at least 2 usable renders; got {res1.pixels.n} of {len(items)}" + first_reasons(out.skipped))
    out.pixels = res1.pixels
    out.scalar = to_scalar(res1.pixels.mean, color)
    return out


def _time_scale(times: Sequence[float], time_normalize: bool | None) -> tuple[float, bool]:
    """``(mean render time or 1, whether errors are time-normalised)``."""
    t = np.asarray(times, dtype=np.float64)
    known = bool(np.all(np.isfinite(t)) and np.all(t > 0))
    if time_normalize is None:
        time_normalize = known
    if time_normalize and not known:
        raise InputError("time normalisation needs every render's time (EXR header, sidecar or file name); some are unknown")
    return (float(t.mean()) if time_normalize else 1.0), bool(time_normalize)


def _method_options(convention: str, quantity: str, rel: str | None, time_normalize: bool, scale: float, *, color: str) -> dict[str, Any]:
    """The options that name the error and spectrum conventions."""
    from ..spectra import CONVENTIONS

    y = "Y" if quantity == "luminance" else quantity if "," not in quantity else f"({quantity})"
    error_desc = f"e_n = {y}(render_n) - {y}(reference)" + (" with Y the Rec. 709 luminance of R,G,B" if quantity == "luminance" else "")
    if rel:
        error_desc += f", relative: {RELATIVE_FORMS[rel][0]} with d the difference and r the reference"
    out = {
        "convention": convention,
        "convention_description": CONVENTIONS[convention].description,
        "color": color,
        "relative": rel or False,
        "time_normalized": time_normalize,
        "time_scale": scale,
        "raw_mse": True,
        "error_form": error_desc,
    }
    if time_normalize:
        out["time_normalization"] = (f"spectra, ensemble, SDpp and example error images: e_n times sqrt(mean render time) = sqrt({scale:.6g} s) "
                                     "(power x s, SDpp x sqrt(s)); MSE_n, E[MSE], RMSE and s are raw")
    return out


def _result(res: ChunkResult, pixels: Moments, skipped, shape, scale: float, options: dict[str, Any], *, confidence, interval, borders,
            warn: bool = True) -> Analysis:
    """The :class:`Analysis` from the merged error pass, its renders' independence assessed first (:meth:`Analysis.assessed`)."""
    from ..ensemble import ensemble_columns
    from ..spectra import radial_frequencies

    convention = options["convention"]
    mse = np.asarray(res.mse)  # raw: the headline numbers are never time-normalised
    radial = np.vstack(res.radial) * scale
    freqs = radial_frequencies(shape[0], shape[1], convention=convention)
    em = expected_mse_interval(mse, confidence=confidence, method=interval)
    err = res.error
    position = {i: k for k, i in enumerate(res.index)}
    return Analysis.assessed(
        warn=warn,
        n=len(mse),
        width=int(shape[1]),
        height=int(shape[0]),
        files=list(res.name),
        skipped=skipped,
        mse=mse,
        expected_mse=em,
        rmse=math.sqrt(em.value),
        rmse_sd=rounding_zero(np.std(np.sqrt(mse), ddof=1), np.sqrt(np.max(mse, initial=0.0))),  # 0, not 2.8e-17, for equal MSEs
        frequencies=freqs,
        radial=radial,
        ese=ensemble_columns(mse, radial, freqs, borders=borders),  # a DataFrame on first use (pandas)
        mean_image=pixels.mean,
        std_image=pixels.std,
        sdpp_image=np.sqrt((err.mean * err.mean + err.m2 / err.n) * scale),
        power_image=full_from_streaming(res.power.mean, int(shape[1]), convention) * scale,
        time_s=np.asarray(res.time_s),
        spp=np.asarray(res.spp),
        options=options,
        digests=list(res.digest),
        pair_index=np.asarray([(position[a], position[b]) for a, b in res.pairs], dtype=np.int64).reshape(-1, 2),
        pair_sq_diff=np.asarray(res.pair_sq_diff, dtype=np.float64),
        error_variance_sum=float(err.m2.sum() / (err.n - 1)),
        error_bias_noise_sum=float(np.sum((np.square(err.mean) - err.m2 / (err.n - 1) / err.n) * (err.m2 / (err.n - 1)))),
        mean_error_image=np.array(err.mean, dtype=np.float64),
    )


def _examples(result: Analysis, items: Sequence[Item], idx: list[int], spec: ErrorPass, scale: float) -> dict[str, np.ndarray]:
    """Error images of the lowest-, median- and highest-MSE renders (read again: two by the idle pool workers, if any, one here)."""
    from concurrent.futures.process import BrokenProcessPool

    from ..parallel import submit
    from ..prefetch import Failed, prefetch

    order = np.argsort(result.mse, kind="stable")
    picks = {"lowest": order[0], "median": order[len(order) // 2], "highest": order[-1]}
    opts = {"layer": spec.layer, "channels": spec.channels, "transfer": spec.transfer, "reference": spec.ref_scalar, "color": spec.color,
            "relative": spec.relative, "scale": scale}
    pending = {k: submit(_example_error, items[idx[i]], **opts) if k != "highest" else None for k, i in picks.items()}  # one of three here
    out: dict[str, Any] = dict.fromkeys(picks)

    def here(keys: list[str]) -> None:  # the next decoded in a thread while this one's error image is made
        for key, got in prefetch(lambda kk: _example_error(items[idx[picks[kk]]], **opts), keys):
            if isinstance(got, Failed) and not isinstance(got.error, Skip):
                raise got.error
            out[key] = Skip if isinstance(got, Failed) else got

    here([k for k, f in pending.items() if f is None])  # while the workers read theirs
    for key, fut in pending.items():
        try:
            out[key] = fut.result() if fut is not None else out[key]
        except Skip:
            out[key] = Skip
        except BrokenProcessPool:  # a worker died: this pick is read here
            pass
    here([k for k, v in out.items() if v is None])
    return {k: v for k, v in out.items() if v is not Skip}


def _example_error(item: Item, *, layer, channels, transfer, reference: np.ndarray, color: str, relative, scale: float) -> np.ndarray:
    """One example's error image (:func:`~ese_toolkit.color.error_image` of the decoded render); ``Skip`` as :func:`.read.load_item`."""
    px = load_item(item, layer=layer, channels=channels, transfer=transfer)[0]
    return error_image(px, reference, color=color, relative=relative, scale=scale)
