"""Reading an :class:`~ese_toolkit.analysis.result.Analysis` back from the folder :meth:`~ese_toolkit.analysis.result.Analysis.save` wrote."""

from __future__ import annotations

import csv
import functools
import json
import math
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import EseError, InputError
from ..spectra import convention_of
from ..stats import Interval
from .result import Analysis, Deferred

__all__ = ["load"]


def load(path: str | PathLike) -> Analysis:
    """Read an analysis saved by :meth:`Analysis.save` (or ``ese analyze``).

    The numbers and tables are read at once (without pandas: ``Analysis.ese``
    becomes a DataFrame on first use); the images (``mean_image``,
    ``std_image``, ``sdpp_image``, ``power_image``, ``mean_error_image``,
    ``examples``) on first use, so that ``ese compare SAVED FOLDER`` and
    ``ese convergence``, which need none of them, decode no image.

    Raises
    ------
    InputError
        When ``path`` is not a saved analysis folder, or it is damaged (an
        image file found damaged on first use raises it then).
    """
    d = Path(path)
    if not (d / "summary.json").is_file() or not (d / "radial.npz").is_file():
        raise InputError(f"{d} is not a saved analysis (no summary.json and radial.npz)")
    try:
        s = json.loads((d / "summary.json").read_text())
        options = json.loads((d / "options.json").read_text()) if (d / "options.json").is_file() else {}
        table = _read_columns(d / "renders.csv")
        with np.load(d / "radial.npz") as npz:
            frequency, radial = npz["frequency"], npz["radial"]
        ese_columns = _read_columns(d / "ese.csv")
        missing = [f"{k}.exr" for k in ("mean", "std", "sdpp", "spectrum") if not (d / f"{k}.exr").is_file()]
        if missing:
            raise OSError(f"no {', '.join(missing)}")
    except (OSError, ValueError, KeyError, EseError) as exc:
        raise InputError(f"{d} holds a damaged analysis: {exc}") from None
    em = Interval(**{k: (v if v is not None else float("nan")) for k, v in s["expected_mse"].items()})
    mse, rmse, rmse_sd = np.asarray(table["mse"], dtype=float), float(s["rmse"]), float(s["rmse_sd"])
    old = _old_time_scale(s, options, d)
    if old != 1.0:  # saved before the headline was raw: undo the time normalisation of the MSE numbers
        mse, em, rmse, rmse_sd = mse / old, em.scaled(1.0 / old), rmse / math.sqrt(old), rmse_sd / math.sqrt(old)
    options = {**options, "raw_mse": True}
    n = int(s["n_renders"])
    ind = _load_independence(d)
    nan = np.full(n, np.nan)
    image = functools.partial(_read_saved, d)
    return Analysis(
        n=n,
        width=int(s["width"]),
        height=int(s["height"]),
        files=[str(x) for x in table["file"]],
        skipped=[(x["file"], x["reason"]) for x in s.get("skipped", [])],
        mse=mse,
        expected_mse=em,
        rmse=rmse,
        rmse_sd=rmse_sd,
        frequencies=frequency,
        radial=radial,
        ese=ese_columns,
        mean_image=Deferred(functools.partial(image, "mean")),
        std_image=Deferred(functools.partial(image, "std")),
        sdpp_image=Deferred(functools.partial(image, "sdpp")),
        power_image=Deferred(functools.partial(_read_spectrum, d, s.get("convention"))),
        time_s=np.asarray(table["time_s"], dtype=float) if "time_s" in table else nan,
        spp=np.asarray(table["spp"], dtype=float) if "spp" in table else nan.copy(),
        options={**options, "loaded_from": str(d)},
        examples=Deferred(functools.partial(_read_examples, d)),
        error_bias_noise_sum=float(_or_nan((s.get("bias2") or {}).get("bias_noise_sum"))),
        mean_error_image=Deferred(functools.partial(image, "mean_error", missing=np.zeros((0, 0)))),
        **ind,
    )


def _read_saved(folder: Path, name: str, *, missing: np.ndarray | None = None) -> np.ndarray:
    """``folder/<name>.exr`` as float64 (``missing`` when there is no such file and it is optional)."""
    from ..io import read_image

    f = folder / f"{name}.exr"
    if missing is not None and not f.is_file():
        return missing
    try:
        return read_image(f).pixels.astype(np.float64)
    except (OSError, ValueError, EseError) as exc:
        raise InputError(f"{folder} holds a damaged analysis: {f.name}: {exc}") from None


def _read_spectrum(folder: Path, convention: str | None) -> np.ndarray:
    """The mean power spectrum in its stored layout (``spectrum.exr`` holds the display layout, DC centred)."""
    return convention_of(convention).stored(_read_saved(folder, "spectrum")[:, :, 0])


def _read_examples(folder: Path) -> dict[str, np.ndarray]:
    """The example error images that were saved (``error_lowest|median|highest.exr``)."""
    return {k: _read_saved(folder, f"error_{k}") for k in ("lowest", "median", "highest") if (folder / f"error_{k}.exr").is_file()}


#: Columns of ``renders.csv`` and ``ese.csv`` that hold text, and integers; every other column is float64 (empty cells NaN).
_TEXT_COLUMNS = frozenset({"file", "band"})
_INT_COLUMNS = frozenset({"n"})


def _read_columns(path: Path) -> dict[str, np.ndarray]:
    """A CSV table that :func:`ese_toolkit.tables.write_csv` wrote, as numpy columns (the values pandas' ``read_csv`` gives)."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path.name} is empty")
    head, body = rows[0], rows[1:]
    if any(len(r) != len(head) for r in body):
        raise ValueError(f"{path.name}: rows of unequal length")
    cols = list(zip(*body)) if body else [() for _ in head]
    out = {}
    for name, cells in zip(head, cols):
        if name in _TEXT_COLUMNS:
            out[name] = np.array(cells, dtype=str)
        elif name in _INT_COLUMNS:
            out[name] = np.array(cells, dtype=np.int64)
        else:
            out[name] = np.array([c if c else "nan" for c in cells], dtype=np.float64)
    return out


def _or_nan(x: Any) -> Any:
    """``x``, or NaN for a missing (``None``) number of summary.json."""
    return float("nan") if x is None else x


def _old_time_scale(summary: dict[str, Any], options: dict[str, Any], folder: Path) -> float:
    """The factor an analysis saved before the raw headline multiplied its MSE numbers by (1 for a newer or raw one).

    Older analyses have no ``raw_mse`` option; when time-normalised, their
    ``mse``, ``expected_mse``, ``rmse`` and ``rmse_sd`` were multiplied by
    ``time_scale`` (``rmse`` by its root).
    """
    if options.get("raw_mse") or not (options.get("time_normalized") or summary.get("time_normalized")):
        return 1.0
    scale = options.get("time_scale", (summary.get("provenance") or {}).get("time_scale"))
    try:
        scale = float(scale)
    except (TypeError, ValueError):
        raise InputError(f"{folder} is a time-normalised analysis that records no time_scale: its raw MSE cannot be recovered") from None
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"{folder} records an unusable time_scale {scale!r}")
    return scale


def _load_independence(d: Path) -> dict[str, Any]:
    """The independence arrays of a saved analysis (absent in older ones: empty)."""
    f = d / "independence.npz"
    if not f.is_file():
        return {}
    try:
        z = np.load(f)
        return {
            "digests": [str(x) for x in z["digests"]],
            "pair_index": z["pair_index"].astype(np.int64).reshape(-1, 2),
            "pair_sq_diff": z["pair_sq_diff"].astype(np.float64),
            "error_variance_sum": float(z["error_variance_sum"]),
        }
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{d} holds a damaged analysis: {exc}") from None
