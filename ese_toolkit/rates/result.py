"""The result of :func:`ese_toolkit.rates.convergence` and its files (``convergence.json``, ``convergence.csv``)."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..result import Result
from ..stats import Interval
from .selfconv import SelfConvergence

__all__ = ["SetResult", "BandRate", "Convergence", "CSV_COLUMNS", "load_convergence", "common_label", "tidy_label"]

#: Columns of ``convergence.csv``, one row per set.
CSV_COLUMNS = (
    "path", "label", "budget", "spp", "time_s", "n", "expected_mse", "low", "high",
    "efficiency", "predicted", "ratio", "ratio_low", "ratio_high", "ratio_excludes_one",
)


def tidy_label(label: str) -> str:
    """``label`` without an unclosed bracket and what follows it, and without trailing separators.

    Examples
    --------
    >>> tidy_label("Blender Cycles ("), tidy_label("Blender Cycles (path tracing, 4 spp)"), tidy_label("runs_")
    ('Blender Cycles', 'Blender Cycles (path tracing, 4 spp)', 'runs')
    """
    out = str(label)
    for o, c in ("()", "[]", "{}"):
        while out.count(o) > out.count(c):
            out = out[: out.rindex(o)]
    return out.rstrip(" _-.,;:") or str(label)


def common_label(labels: Sequence[str]) -> str:
    """The sets' common name: their common prefix, cut before an unclosed bracket, without a trailing budget tag.

    ``runs_spp1``, ``runs_spp4`` give ``runs``; ``Blender Cycles (1 spp)``,
    ``Blender Cycles (4 spp)`` give ``Blender Cycles`` (the common prefix
    ``Blender Cycles (`` ends inside a bracket); names with nothing in
    common give the first name.

    Examples
    --------
    >>> common_label(["runs_spp1", "runs_spp4", "runs_spp16"])
    'runs'
    >>> common_label(["Blender Cycles (path tracing, 4 spp, seed set 2)", "Blender Cycles (path tracing, 16 spp, seed set 2)"])
    'Blender Cycles'
    >>> common_label(["pt", "bdpt"])
    'pt'
    """
    labels = [str(x) for x in labels]
    if not labels:
        return ""
    prefix = os.path.commonprefix(labels)
    for o, c in ("()", "[]", "{}"):
        while prefix.count(o) > prefix.count(c):
            prefix = prefix[: prefix.rindex(o)]
    prefix = re.sub(r"[\d_\-.,;: ]*$", "", prefix)
    prefix = re.sub(r"[_\-. ]+(spp|t|time|budget)$", "", prefix, flags=re.I)
    return prefix.rstrip(" _-.,;:") or labels[0]


@dataclass(frozen=True)
class SetResult:
    """One set: its budget, ``E[MSE]`` with interval, mean spp and time, efficiency ``1/(E[MSE] t)``, and the proxy's prediction from the smallest set.

    ``predicted``, ``ratio`` (measured/predicted), ``ratio_low``,
    ``ratio_high`` are ``None`` for the smallest set.
    """

    path: str
    label: str
    budget: float
    n: int
    expected_mse: float
    low: float
    high: float
    spp: float | None = None
    time_s: float | None = None
    predicted: float | None = None
    ratio: float | None = None
    ratio_low: float | None = None
    ratio_high: float | None = None

    @property
    def efficiency(self) -> float | None:
        """``1 / (E[MSE] t)``, ``t`` the mean render time; ``None`` without times."""
        return None if self.time_s is None or self.expected_mse <= 0 else 1.0 / (self.expected_mse * self.time_s)

    @property
    def ratio_excludes_one(self) -> bool | None:
        if self.ratio_low is None:
            return None
        return bool(self.ratio_low > 1.0 or self.ratio_high < 1.0)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in CSV_COLUMNS}


@dataclass(frozen=True)
class BandRate:
    """The rate of one frequency band: ``band`` (name), ``lo``/``hi`` (cycles per pixel), ``beta`` with ``low``/``high``, ``p_rate_one``."""

    band: str
    lo: float
    hi: float
    beta: float
    low: float
    high: float
    p_rate_one: float

    def to_dict(self) -> dict[str, Any]:
        return {"band": self.band, "lo": self.lo, "hi": self.hi, "beta": self.beta, "low": self.low, "high": self.high, "p_rate_one": self.p_rate_one}


@dataclass(frozen=True, eq=False)
class Convergence(Result):
    """How one algorithm converges over several render sets (see :func:`~ese_toolkit.rates.convergence`).

    Attributes carry the names of ``convergence.json``: ``beta`` (an
    :class:`~ese_toolkit.stats.Interval`: value, low, high, confidence,
    method), ``p_rate_one`` (p-value of beta = 1), ``bias2`` (``b^2`` of the
    largest set's self-convergence, an ``Interval``, or ``None``), ``bands``
    (:class:`BandRate` per frequency band), ``sets`` (:class:`SetResult`, by
    budget), ``budget_axis`` (``"spp"``, ``"time"`` or ``"budget"``); plus
    ``log_c`` (the fit's intercept, ``E = exp(log_c) b^-beta``), ``beta_se``,
    ``self_convergence`` (the full :class:`SelfConvergence` or ``None``),
    ``label``, ``estimators`` and ``messages``.
    """

    beta: Interval
    p_rate_one: float
    bias2: Interval | None
    bands: tuple[BandRate, ...]
    sets: tuple[SetResult, ...]
    budget_axis: str
    log_c: float
    beta_se: float
    self_convergence: SelfConvergence | None = None
    label: str = ""
    estimators: dict[str, str] = field(default_factory=dict)

    #: convergence.json escapes non-ASCII characters (as it always has).
    json_ascii = True

    @property
    def budgets(self) -> np.ndarray:
        return np.array([s.budget for s in self.sets])

    def fitted(self, budget: np.ndarray | float) -> np.ndarray:
        """The fitted ``E[MSE] = C b^-beta`` at ``budget``."""
        return np.exp(self.log_c - self.beta.value * np.log(np.asarray(budget, dtype=float)))

    @property
    def rate_verdict(self) -> str:
        b = self.beta
        if b.low <= 1.0 <= b.high:
            return f"beta = {b.value:.3f} [{b.low:.3f}, {b.high:.3f}]: consistent with the 1/b rate of unbiased Monte Carlo (p = {self.p_rate_one:.3g})"
        side = "faster" if b.low > 1.0 else "slower"
        return f"beta = {b.value:.3f} [{b.low:.3f}, {b.high:.3f}]: converges {side} than 1/b (p = {self.p_rate_one:.3g})"

    @property
    def messages(self) -> list[str]:
        """One line each: the rate, the proxy's failures, the self-convergence verdict."""
        out = [self.rate_verdict]
        for s in self.sets:
            if s.ratio_excludes_one:
                out.append(
                    f"proxy prediction fails at {self.budget_axis} {s.budget:g}: measured/predicted = {s.ratio:.3g} [{s.ratio_low:.3g}, {s.ratio_high:.3g}]"
                )
        if self.self_convergence is not None:
            out.append(self.self_convergence.message())
        return out

    def to_dict(self) -> dict[str, Any]:
        """The content of ``convergence.json``."""
        b = self.beta
        return {
            "label": self.label,
            "budget_axis": self.budget_axis,
            "beta": {"value": b.value, "low": b.low, "high": b.high, "confidence": b.confidence, "method": b.method, "se": self.beta_se},
            "p_rate_one": self.p_rate_one,
            "log_c": self.log_c,
            "bias2": None if self.bias2 is None else {"value": self.bias2.value, "low": self.bias2.low, "high": self.bias2.high, "confidence": self.bias2.confidence, "method": self.bias2.method},
            "self_convergence": None if self.self_convergence is None else self.self_convergence.to_dict(),
            "bands": [x.to_dict() for x in self.bands],
            "sets": [s.to_dict() for s in self.sets],
            "messages": self.messages,
            "estimators": dict(self.estimators),
        }

    def save(self, out_dir: str | PathLike, *, plots: bool = True, others: Sequence[Convergence] = ()) -> Path:
        """Write ``convergence.json``, ``convergence.csv`` and (``plots``) the figures into ``out_dir``; returns the folder.

        ``others``: more results (e.g. other algorithms, :func:`load_convergence`) drawn in the same figure.
        """
        import pandas as pd

        from ..analysis.read import refuse_input_folder

        out = Path(out_dir)
        for st in self.sets:
            if Path(st.path).is_dir():
                refuse_input_folder(out, {"input_dir": st.path})
        out.mkdir(parents=True, exist_ok=True)
        self.write_json(out / "convergence.json")
        pd.DataFrame([s.to_dict() for s in self.sets], columns=list(CSV_COLUMNS)).to_csv(out / "convergence.csv", index=False)
        if plots:
            from .plots import save_convergence_plots

            save_convergence_plots([self, *others], out)
        return out


def _num(x: Any) -> float:
    return float("nan") if x is None else float(x)


def _interval(d: dict[str, Any], n: int) -> Interval:
    return Interval(_num(d["value"]), _num(d["low"]), _num(d["high"]), float(d.get("confidence", 0.95)), str(d.get("method", "")), n)


def _from_dict(d: dict[str, Any]) -> Convergence:
    sets = tuple(SetResult(**{k: s.get(k) for k in SetResult.__dataclass_fields__}) for s in d["sets"])
    n = sum(int(s.n) for s in sets)
    sc = None
    if d.get("self_convergence"):
        x = d["self_convergence"]
        sc = SelfConvergence(
            ks=np.asarray(x["ks"], dtype=float), mse=np.asarray(x["mse"], dtype=float), n_groups=np.asarray(x["n_groups"]),
            bias2=_interval(x["bias2"], int(x["n"])), v=_num(x["v"]), verdict=str(x["verdict"]), n=int(x["n"]), method=str(x["method"]),
        )
    return Convergence(
        beta=_interval(d["beta"], n),
        p_rate_one=_num(d["p_rate_one"]),
        bias2=None if d.get("bias2") is None else _interval(d["bias2"], sc.n if sc else n),
        bands=tuple(BandRate(b["band"], _num(b["lo"]), _num(b.get("hi")) if b.get("hi") is not None else float("inf"), _num(b["beta"]), _num(b["low"]), _num(b["high"]), _num(b["p_rate_one"])) for b in d["bands"]),
        sets=sets,
        budget_axis=str(d["budget_axis"]),
        log_c=_num(d["log_c"]),
        beta_se=_num(d["beta"].get("se")),
        self_convergence=sc,
        label=tidy_label(str(d.get("label", ""))) if d.get("label") else "",
        estimators=dict(d.get("estimators", {})),
    )


def load_convergence(path: str | PathLike) -> Convergence:
    """Read a :class:`Convergence` saved by :meth:`Convergence.save` (a folder, or its ``convergence.json``).

    Raises
    ------
    InputError
        No ``convergence.json``, or a damaged one.
    """
    p = Path(path)
    f = p / "convergence.json" if p.is_dir() else p
    if not f.is_file():
        raise InputError(f"{p} holds no convergence.json (written by ese convergence --out)")
    try:
        return _from_dict(json.loads(f.read_text()))
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{f} is damaged: {exc}") from None
