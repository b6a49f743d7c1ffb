"""Reading an :class:`~ese_toolkit.analysis.result.Analysis` back from the folder :meth:`~ese_toolkit.analysis.result.Analysis.save` wrote."""

from __future__ import annotations

import json
import math
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import EseError, InputError
from ..spectra import convention_of
from ..stats import Interval
from .result import Analysis

__all__ = ["load"]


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
    em = Interval(**{k: (v if v is not None else float("nan")) for k, v in s["expected_mse"].items()})
    mse, rmse, rmse_sd = table["mse"].to_numpy(dtype=float), float(s["rmse"]), float(s["rmse_sd"])
    old = _old_time_scale(s, options, d)
    if old != 1.0:  # saved before the headline was raw: undo the time normalisation of the MSE numbers
        mse, em, rmse, rmse_sd = mse / old, em.scaled(1.0 / old), rmse / math.sqrt(old), rmse_sd / math.sqrt(old)
    options = {**options, "raw_mse": True}
    spec = convention_of(s.get("convention")).stored(imgs["spectrum"][:, :, 0])
    ex = {}
    for k in ("lowest", "median", "highest"):
        f = d / f"error_{k}.exr"
        if f.is_file():
            ex[k] = read_image(f).pixels.astype(np.float64)
    me = read_image(d / "mean_error.exr").pixels.astype(np.float64) if (d / "mean_error.exr").is_file() else np.zeros((0, 0))
    n = int(s["n_renders"])
    ind = _load_independence(d)
    nan = np.full(n, np.nan)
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
        error_bias_noise_sum=float(_or_nan((s.get("bias2") or {}).get("bias_noise_sum"))),
        mean_error_image=me,
        **ind,
    )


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
