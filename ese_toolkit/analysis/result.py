"""The :class:`Analysis` result: its numbers, its summary, and saving it (loading: :mod:`.saved`).

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from collections.abc import Callable
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..color import COLOR_MODES
from ..errors import InputError
from ..result import Result
from ..spectra import convention_of
from ..stats import INTERVAL_METHODS, Interval
from .bias import BIAS2_METHOD, VARIANCE_METHOD
from .efficiency import EFFICIENCY_UNIT, MSE_TIME_UNIT, efficiency, mse_x_mean_time
from .read import refuse_input_folder
from .writes import SAVED_COMPRESSION, TABLES_S, ExrWrites, write_seconds

__all__ = ["Analysis", "Deferred", "SAVED_COMPRESSION"]


@dataclass(frozen=True, eq=False)
class Analysis(Result):
    """The result of :func:`analyze`: every number of the method for one render set.

    Attributes are those of the toolkit's public interface: ``n``, ``width``,
    ``height``, ``files`` (used renders, input order), ``skipped`` (``[(name,
    reason)]``), ``mse`` (per render), ``expected_mse`` (an
    :class:`~ese_toolkit.stats.Interval`), ``rmse``, ``rmse_sd``,
    ``frequencies``, ``radial`` (``N x K``), ``ese`` (a DataFrame with
    ``band, lo, hi, n, frequency, power``; it may be given as the dict of
    its columns, :func:`~ese_toolkit.ensemble.ensemble_columns`, made a
    DataFrame on first use, so that an analysis that is only saved or drawn
    never imports pandas; ``ese_columns`` gives the columns either way), ``mean_image``, ``std_image``,
    ``sdpp_image``; plus ``power_image`` (mean 2D spectrum, DC at
    ``[0, 0]`` for ``normalized``, centred for ``paper``), ``time_s`` and
    ``spp`` per render (NaN where unknown), ``examples`` (error images of the
    lowest-, median- and highest-MSE renders) and ``options`` (provenance).

    ``mse``, ``expected_mse``, ``rmse`` and ``rmse_sd`` are always the plain
    (raw) MSE. With ``options["time_normalized"]``, ``radial``, ``ese``,
    ``power_image`` and ``sdpp_image ** 2`` (and the example error images,
    squared) carry the factor :attr:`spectrum_scale`, the mean render time
    (units x s). The equal-time figure is :attr:`mse_x_mean_time` (MSE·s).

    For the independence assessment (:mod:`ese_toolkit.independence`):
    ``digests`` (a hash of each used render's decoded pixels, in the order
    of ``files``; ``options["digest_method"]`` names it), ``pair_index``
    (``P x 2`` positions in ``files`` of consecutive used renders within a
    chunk), ``pair_sq_diff`` (``D_ab = sum over pixels and channels of
    (e_a - e_b)^2``, raw units, before time normalisation) and
    ``error_variance_sum`` (sum over pixels and channels of the per-pixel
    sample variance, N-1, of the error image, raw units), so that
    ``rho_ab = 1 - D_ab / (2 error_variance_sum)`` is a pooled correlation of
    two renders' errors.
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
    digests: list[str] = field(default_factory=list)
    pair_index: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    pair_sq_diff: np.ndarray = field(default_factory=lambda: np.zeros(0))
    error_variance_sum: float = float("nan")
    #: Sum over pixel elements of ((mean error)^2 - s^2/N) x s^2 (raw): the plug-in for the bias2 interval (:mod:`.bias`).
    error_bias_noise_sum: float = float("nan")
    #: The per-pixel mean error ``X̄ - R`` (raw, the error's shape); empty when not known (older saved analyses).
    mean_error_image: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    #: summary.json and options.json escape non-ASCII characters (as they always have).
    json_ascii = True

    @classmethod
    def assessed(cls, *, warn: bool = True, **fields: Any) -> Analysis:
        """An :class:`Analysis` of ``fields`` whose renders' independence is assessed before it is built (:mod:`ese_toolkit.independence`).

        ``options["independence"]`` gets the assessment's ``to_dict()``, the
        ``expected_mse`` interval is marked unreliable when the renders are
        not independent (:func:`~ese_toolkit.independence.mark_interval`),
        and, with ``warn``, one :class:`~ese_toolkit.independence.IndependenceWarning`
        names the groups. Fields without the streamed data (``digests``,
        ``pair_index``, ``pair_sq_diff``, ``error_variance_sum``) are built as they are.
        """
        import warnings
        from types import SimpleNamespace

        from ..independence import IndependenceWarning, independence_from_analysis, mark_interval

        keys = ("digests", "pair_index", "pair_sq_diff", "error_variance_sum", "files")
        try:
            ind = independence_from_analysis(SimpleNamespace(**{k: fields.get(k) for k in keys}))
        except ValueError:
            return cls(**fields)
        fields["options"]["independence"] = ind.to_dict()
        fields["expected_mse"] = mark_interval(fields["expected_mse"], ind)
        if warn and not ind.independent:
            warnings.warn(ind.message, IndependenceWarning, stacklevel=3)
        return cls(**fields)

    # Convenience -------------------------------------------------------------
    @property
    def name(self) -> str:
        """A label for plots and tables (``options['name']``, else the input folder's name)."""
        o = self.options
        return str(o.get("name") or o.get("default_name") or Path(str(o.get("input", "renders"))).name or "renders")

    @property
    def mean_time_s(self) -> float | None:
        """Mean render time (s); ``None`` unless every render's time is known."""
        return _mean_if_known(self.time_s, self.n)

    @property
    def mean_spp(self) -> float | None:
        """Mean samples per pixel; ``None`` unless every render's spp is known."""
        return _mean_if_known(self.spp, self.n)

    @property
    def spectrum_scale(self) -> float:
        """The factor the spectra, ``ese``, ``power_image`` and ``sdpp_image ** 2`` carry: the mean time (s) when time-normalised, else 1."""
        o = self.options
        return float(o.get("time_scale") or 1.0) if o.get("time_normalized") else 1.0

    @functools.cached_property
    def mse_x_mean_time(self) -> Interval | None:
        """``E[MSE] x mean render time`` in MSE·s with its interval (:mod:`.efficiency`); ``None`` unless every render's time is known."""
        if self.mean_time_s is None or self.n < 2 or not np.all(self.time_s > 0):
            return None
        method = self.options.get("interval_method")
        iv = mse_x_mean_time(self.mse, self.time_s, confidence=self.expected_mse.confidence,
                             method=method if method in INTERVAL_METHODS else "bootstrap-t")
        ind = self.options.get("independence") or {}
        if ind.get("independent") is False:  # as the E[MSE] interval (ese_toolkit.independence.mark_interval)
            why = str(ind.get("message") or "renders are not independent")
            iv = replace(iv, reliable=False, note=f"{iv.note}; {why}" if iv.note else why)
        return iv

    @functools.cached_property
    def bias_variance(self) -> tuple[Interval, float]:
        """``(bias2, variance)``: the split of ``E[MSE]`` (:mod:`.bias`); ``bias2 + variance == expected_mse.value`` exactly."""
        from .bias import bias_variance

        return bias_variance(self.expected_mse.value, self.error_variance_sum, int(np.size(self.sdpp_image)), n=self.n, mse=self.mse,
                             pair_index=self.pair_index, pair_sq_diff=self.pair_sq_diff, bias_noise_sum=self.error_bias_noise_sum,
                             confidence=self.expected_mse.confidence)

    @property
    def efficiency(self) -> float | None:
        """``1 / (E[MSE] x mean time)`` in 1/(MSE·s), as :mod:`ese_toolkit.rates` defines it; ``None`` without times."""
        iv = self.mse_x_mean_time
        return None if iv is None else efficiency(iv)[0]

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
        cols = self.ese_columns
        rows = np.asarray(cols["band"]) == label
        if not rows.any():
            raise InputError(f"no band {label!r}; the bands are {', '.join(dict.fromkeys(cols['band'].tolist()))}")
        return np.asarray(cols["power"], dtype=np.float64)[rows]

    def proxy_prediction(self, k: float | np.ndarray) -> Interval | list[Interval]:
        """Expected MSE of the proxy with ``k`` times the budget: ``E / k`` (unbiased algorithms)."""
        ks = np.atleast_1d(np.asarray(k, dtype=float))
        out = [self.expected_mse.scaled(1.0 / kk) for kk in ks]
        return out[0] if np.ndim(k) == 0 else out

    def to_dict(self) -> dict[str, Any]:
        """The content of ``summary.json`` (:meth:`summary`)."""
        return self.summary()

    @property
    def messages(self) -> tuple[str, ...]:
        """One line each: the headline ``E[MSE]`` with its interval, each skipped render, the independence verdict when it failed."""
        em = self.expected_mse
        head = f"{self.name}: E[MSE] = {em.value:.6g} [{em.low:.6g}, {em.high:.6g}] ({em.confidence:.0%}, {em.method}), {self.n} renders"
        ind = self.options.get("independence") or {}
        return (head, *(f"skipped {f}: {r}" for f, r in self.skipped),
                *((str(ind.get("message")),) if ind.get("independent") is False and ind.get("message") else ()))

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
        b2, var = self.bias_variance
        d["bias2"] = {"value": b2.value, "low": b2.low, "high": b2.high, "confidence": b2.confidence, "method": b2.method,
                      "bias_noise_sum": self.error_bias_noise_sum}
        d["variance"] = {"value": var}
        if self.mean_time_s is not None:
            d["time_s"] = self.mean_time_s
        d.update(self._timed_figures())
        d["units"] = self.units()
        if self.mean_spp is not None:
            d["spp"] = self.mean_spp
        d["caption"] = self.caption
        d["estimators"] = {
            "mse": "MSE_n = mean over pixels" + (COLOR_MODES[o["color"]].mse_over if o.get("color") in COLOR_MODES else "") + " of e_n^2",
            "error": o.get("error_form"),
            "expected_mse": "E[MSE] = mean_n MSE_n (Celarek et al. 2019, estimate C); interval: " + self.expected_mse.method,
            "rmse": "sqrt(E[MSE])",
            "bias2": BIAS2_METHOD,
            "variance": VARIANCE_METHOD + "; bias2 + variance = E[MSE]",
            "rmse_sd": "s = std_n(sqrt(MSE_n)), N-1 denominator",
            **({"mse_x_mean_time": self.mse_x_mean_time.method, "efficiency": "1 / (E[MSE] x mean time)"} if self.mse_x_mean_time else {}),
            **({"time_normalization": o["time_normalization"]} if o.get("time_normalized") and o.get("time_normalization") else {}),
            "sdpp": "SDpp = sqrt(mean_n e_n^2) per pixel, against the reference",
            "std_image": "per-pixel sample standard deviation of the renders (N-1)",
            "spectrum": o.get("convention_description"),
            "ese": "renders sorted by MSE (stable); band a-b holds sorted indices floor(aN/100)..floor(bN/100)-1; curve = mean radial average",
        }
        d["borders"] = list(o.get("borders", ()))
        d["provenance"] = {k: o.get(k) for k in ("input", "toolkit_version", "date", "layer", "channels", "interval_method", "time_scale", "name",
                                                 "reference_layer", "reference_channels", "quantity", "compression", "pixel_type", "lossy_storage", "default_name",
                                                 "reference_digest", "input_transfer", "formats", "mixed", "crop")}
        if o.get("independence") is not None:
            d["independence"] = o["independence"]
        return d

    def units(self) -> dict[str, str]:
        """The unit of each reported quantity (``summary.json: units``): raw MSE for the headline, x s where time-normalised."""
        mse = "relative MSE" if self.options.get("relative") else "MSE"
        tn = bool(self.options.get("time_normalized"))
        out = {
            "expected_mse": mse + " (raw, not time-normalised)",
            "bias2": mse + " (raw)",
            "variance": mse + " (raw)",
            "rmse": f"sqrt({mse})",
            "radial": "error power" + (" x s" if tn else ""),
            "ese": "error power" + (" x s" if tn else ""),
            "spectrum": "error power" + (" x s" if tn else ""),
            "sdpp": "error" + (" x sqrt(s)" if tn else ""),
            "error_images": "error" + (" x sqrt(s)" if tn else ""),
        }
        if self.mse_x_mean_time is not None:
            out["mse_x_mean_time"] = MSE_TIME_UNIT if mse == "MSE" else f"{mse}·s"
            out["efficiency"] = EFFICIENCY_UNIT
        return out

    def _timed_figures(self) -> dict[str, Any]:
        """``mse_x_mean_time`` (with interval and unit) and ``efficiency`` for ``summary.json``; empty without times."""
        iv = self.mse_x_mean_time
        if iv is None:
            return {}
        eff, lo, hi = efficiency(iv)
        return {"mse_x_mean_time": iv.to_dict(), "mse_x_mean_time_unit": MSE_TIME_UNIT,
                "efficiency": eff, "efficiency_interval": [lo, hi], "efficiency_unit": EFFICIENCY_UNIT}

    # Persistence -------------------------------------------------------------
    def save(self, out_dir: str | PathLike, *, plots: bool = True, report: bool = True) -> Path:
        """Write what ``ese analyze`` writes into ``out_dir``; returns the folder.

        Files: ``summary.json``, ``renders.csv`` (file, mse, rmse, time_s,
        spp), ``ese.csv`` (band, lo, hi, n, frequency, power), ``radial.npz``
        (``frequency`` K, ``radial`` N x K, ``files`` N, ``mse`` N: the
        per-render radial averages in input order), ``mean.exr``, ``std.exr``,
        ``sdpp.exr``, ``spectrum.exr`` (mean 2D power, DC centred), the error
        images ``error_lowest|median|highest.exr``, ``mean_error.exr`` (the mean error ``X̄ - R``), ``independence.npz``
        (``digests``, ``pair_index``, ``pair_sq_diff``, ``error_variance_sum``),
        plots and ``report.html`` (with ``plots=False``: no PNG files, and a
        report of the tables only). The EXR files are float32, compressed
        losslessly as :data:`SAVED_COMPRESSION` says.

        The work overlaps (two cores): the figures' child process is forked
        first (:func:`ese_toolkit.plots.save_analysis_plots`); this process
        then writes the EXR files in a thread (OpenEXR releases the
        interpreter lock) and the tables, and draws its share of the
        figures; the report, which embeds them, comes last.
        """
        out = Path(out_dir)
        refuse_input_folder(out, self.options)
        out.mkdir(parents=True, exist_ok=True)
        _ = self.bias_variance  # once, before the fork: summary.json and the bias figure both need it
        images = self._images()
        writing: list[ExrWrites] = []

        def alongside() -> None:  # needs no figure: runs while the figures' child draws
            writing.append(ExrWrites.start(out, images))
            self._write_tables(out)

        try:
            if plots:
                from ..plots import save_analysis_plots

                # the EXR thread runs beside this process' drawing, on either core: half of it counts on this side
                save_analysis_plots(self, out, alongside=alongside, alongside_cost=TABLES_S + 0.5 * write_seconds(images))
            else:
                alongside()
            if report:
                _report(self, out, figures_saved=plots)
        finally:
            for w in writing:
                w.wait()
        return out

    def _images(self) -> dict[str, np.ndarray]:
        """The EXR outputs by file stem (the spectrum in its display layout, DC centred)."""
        spec = convention_of(self.options.get("convention")).display(self.power_image)
        return {"mean": self.mean_image, "std": self.std_image, "sdpp": self.sdpp_image, "spectrum": spec,
                **({"mean_error": self.mean_error_image} if self.mean_error_image.size else {}),
                **{f"error_{k}": img for k, img in self.examples.items()}}

    def _write_tables(self, out: Path) -> None:
        """``summary.json``, ``renders.csv``, ``ese.csv``, ``radial.npz``, ``independence.npz``, ``options.json``."""
        from ..tables import write_csv

        self.write_json(out / "summary.json")
        table = {"file": self.files, "mse": self.mse, "rmse": np.sqrt(self.mse)}
        if self.mean_time_s is not None:
            table["mse_x_mean_time"] = self.mse * self.mean_time_s
        if np.isfinite(self.time_s).any():
            table["time_s"] = self.time_s
        if np.isfinite(self.spp).any():
            table["spp"] = self.spp
        write_csv(out / "renders.csv", table)
        write_csv(out / "ese.csv", self.ese_columns)
        np.savez_compressed(
            out / "radial.npz",
            frequency=self.frequencies,
            radial=self.radial,
            files=np.array(self.files, dtype=str),
            mse=self.mse,
            convention=np.array(self.options.get("convention", "")),
        )
        np.savez_compressed(
            out / "independence.npz",
            digests=np.array(self.digests, dtype=str),
            pair_index=np.asarray(self.pair_index, dtype=np.int64).reshape(-1, 2),
            pair_sq_diff=np.asarray(self.pair_sq_diff, dtype=np.float64),
            error_variance_sum=np.float64(self.error_variance_sum),
        )
        self.write_json(out / "options.json", self.options)


def _mean_if_known(values: np.ndarray, n: int) -> float | None:
    """The mean of ``values`` when all ``n`` are finite, else ``None`` (:attr:`Analysis.mean_time_s`, :attr:`Analysis.mean_spp`)."""
    v = values[np.isfinite(values)] if values.size else values
    return float(v.mean()) if v.size == n and n else None


def _ese_table(self: Analysis) -> Any:
    table = self.__dict__["ese"]
    if isinstance(table, dict):  # the columns (ensemble_columns): made a DataFrame on first use
        import pandas as pd

        table = self.__dict__["ese"] = pd.DataFrame(table)
    return table


def _set_ese(self: Analysis, table: Any) -> None:
    self.__dict__["ese"] = table


def _ese_columns(self: Analysis) -> dict[str, np.ndarray]:
    table = self.__dict__["ese"]
    if isinstance(table, dict):
        return table
    return {c: table[c].to_numpy() for c in table.columns}


# After @dataclass has made ``ese`` a field: the property keeps it one (init,
# repr, eq, ``vars()``: the value stays under its own name in ``__dict__``,
# which a data descriptor shadows) and makes a table given as its columns a
# DataFrame on first use.
Analysis.ese = property(_ese_table, _set_ese, doc="The ensemble table (``band, lo, hi, n, frequency, power``), a pandas DataFrame.")
Analysis.ese_columns = property(_ese_columns, doc="The ensemble table's columns as numpy arrays (no pandas needed).")


class Deferred:
    """A field value made on first use: :func:`~ese_toolkit.analysis.load` gives the images of a saved analysis so.

    ``read()`` returns the value; the field then holds it. Only the fields
    of :data:`_DEFERRABLE` accept one.
    """

    __slots__ = ("read",)

    def __init__(self, read: Callable[[], Any]) -> None:
        self.read = read


#: Fields an :class:`Analysis` may be given as a :class:`Deferred` (what ``load`` reads on first use).
_DEFERRABLE = ("mean_image", "std_image", "sdpp_image", "power_image", "mean_error_image", "examples")


def _deferrable(name: str) -> property:
    """A data descriptor over field ``name`` (its value stays in ``__dict__``, as ``ese``'s) that resolves a :class:`Deferred` once."""

    def get(self: Analysis) -> Any:
        v = self.__dict__[name]
        if isinstance(v, Deferred):
            v = self.__dict__[name] = v.read()
        return v

    def put(self: Analysis, value: Any) -> None:
        self.__dict__[name] = value

    return property(get, put, doc=f"``{name}`` (read on first use when the analysis was loaded).")


for _name in _DEFERRABLE:
    setattr(Analysis, _name, _deferrable(_name))


def _report(analysis: Analysis, out: Path, *, figures_saved: bool) -> None:
    """``OUT/report.html``, embedding the saved figures; the tables only when no figures were saved."""
    from ..report import write_report

    write_report([analysis], out / "report.html", assets=out if figures_saved else None, figures=figures_saved)
