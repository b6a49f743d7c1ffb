"""The input stage: each render set (folder, saved analysis or :class:`~ese_toolkit.Analysis`) as per-render numbers and a budget.

Per set it keeps what the fits need and nothing image-sized: the per-render
MSE (not time-normalised), the per-render mean radial power in the
:data:`FREQUENCY_BANDS`, the mean spp and mean render time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..spectra import FREQUENCY_RANGES as FREQUENCY_BANDS  # the per-band rates use the gates' ranges

__all__ = ["FREQUENCY_BANDS", "BUDGET_AXES", "BudgetSet", "read_set", "band_powers", "choose_budget"]

#: Budget axes -> what they measure.
BUDGET_AXES: dict[str, str] = {"spp": "samples per pixel (mean over the renders)", "time": "render time in seconds (mean over the renders)"}


@dataclass(frozen=True, eq=False)
class BudgetSet:
    """One set of independent renders at one budget, as the fits need it (see the module docstring).

    Not the discovered files (that is :class:`ese_toolkit.io.RenderSet`): the per-render numbers made of them.
    """

    path: str
    label: str
    width: int
    height: int
    mse: np.ndarray
    bands: np.ndarray
    spp: float | None
    time_s: float | None
    renders: Any
    reference: Any

    @property
    def n(self) -> int:
        return len(self.mse)

    def columns(self) -> np.ndarray:
        """``n x (1 + bands)``: MSE, then the band powers (what the bootstrap resamples)."""
        return np.column_stack([self.mse, self.bands])


def band_powers(radial: np.ndarray, frequencies: np.ndarray) -> np.ndarray:
    """``N x 3``: each render's mean radial power over the low, mid and high :data:`FREQUENCY_BANDS`."""
    cols = []
    for lo, hi in FREQUENCY_BANDS.values():
        sel = (frequencies >= lo) & (frequencies < hi) & (frequencies > 0)
        cols.append(radial[:, sel].mean(axis=1) if sel.any() else np.full(radial.shape[0], np.nan))
    return np.stack(cols, axis=1)


def _is_saved(source: Any) -> bool:
    if not isinstance(source, (str, PathLike)):
        return False
    p = Path(source)
    return p.is_dir() and (p / "summary.json").is_file() and (p / "radial.npz").is_file()


def read_set(
    source: Any,
    *,
    reference: Any = None,
    color: str = "luminance",
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    workers: int | None = None,
    progress: Any = False,
    input_transfer: str | None = None,
    dask: Any = None,
    crop: Any = None,
    riders: Any = None,
) -> BudgetSet:
    """One :class:`BudgetSet` from a render folder (analysed here), a saved analysis folder, or an ``Analysis``.

    ``riders``: a :class:`~ese_toolkit.analysis.stages.Riders` the analysis of a
    render folder feeds (its merged results in ``riders.results``); not used otherwise.

    Raises
    ------
    InputError
        The set has no reference (neither ``reference`` nor one beside the
        renders); what :func:`ese_toolkit.analyze` or :func:`ese_toolkit.load` raise.
    """
    from .. import analysis as _analysis

    renders = None
    if isinstance(source, _analysis.Analysis):
        a, path = source, str(source.options.get("input", source.name))
    elif _is_saved(source):
        a, path = _analysis.load(source), str(source)
    else:
        a = _analysis.analyze(
            source, reference, color=color, time_normalize=False, examples=False, layer=layer, channels=channels, workers=workers, progress=progress,
            input_transfer=input_transfer, dask=dask, crop=crop, riders=riders,
        )
        path = str(source) if isinstance(source, (str, PathLike)) else str(a.options.get("input", "renders"))
        renders = source
    ref_label = a.options.get("reference")
    if ref_label in (None, "mean of the renders"):
        raise InputError(f"{path}: no reference (pass --reference, or put reference.exr beside the renders); convergence is measured against one")
    scale = a.spectrum_scale  # the spectra's time normalisation; mse is raw
    if renders is None and a.options.get("input_dir") and Path(a.options["input_dir"]).is_dir():
        renders = a.options["input_dir"]
    return BudgetSet(
        path=path,
        label=a.name,
        width=a.width,
        height=a.height,
        mse=np.asarray(a.mse, dtype=np.float64),
        bands=band_powers(np.asarray(a.radial, dtype=np.float64) / scale, np.asarray(a.frequencies)),
        spp=a.mean_spp,
        time_s=a.mean_time_s,
        renders=renders,
        reference=reference if reference is not None else (ref_label if ref_label != "array" else None),
    )


def choose_budget(sets: Sequence[BudgetSet], budget: str | None, budgets: Sequence[float] | None) -> tuple[str, np.ndarray]:
    """``(axis, budget per set)``: the explicit ``budgets``, else ``budget`` (``"spp"``/``"time"``), else spp when every set has it, else time.

    Raises
    ------
    InputError
        A budget missing from a set's metadata, non-positive budgets, or
        fewer than 2 distinct budgets.
    """
    if budgets is not None:
        b = np.asarray([float(x) for x in budgets], dtype=np.float64)
        if b.shape != (len(sets),):
            raise InputError(f"got {b.size} budgets for {len(sets)} sets")
        axis = budget or "budget"
    else:
        if budget is None:
            budget = "spp" if all(s.spp is not None for s in sets) else "time" if all(s.time_s is not None for s in sets) else None
            if budget is None:
                missing = next(s.path for s in sets if s.spp is None)
                raise InputError(f"{missing}: no spp or time in its metadata; pass the budgets (--budgets 1,4,16,...)")
        if budget not in BUDGET_AXES:
            raise InputError(f"budget must be one of {', '.join(BUDGET_AXES)}; got {budget!r}")
        vals = [s.spp if budget == "spp" else s.time_s for s in sets]
        for s, v in zip(sets, vals):
            if v is None:
                raise InputError(f"{s.path}: not every render has a known {budget}; pass the budgets (--budgets 1,4,16,...) or another --budget")
        b, axis = np.asarray(vals, dtype=np.float64), budget
    if not np.all(np.isfinite(b) & (b > 0)):
        raise InputError(f"budgets must be positive; got {', '.join(f'{x:g}' for x in b)}")
    if np.unique(b).size < 2:
        raise InputError(f"a rate needs sets at 2 or more different budgets; all are at {b[0]:g}")
    return axis, b
