"""``convergence()``: the stages (read, fit, proxy check, self-convergence) put together."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..spec import ReadSpec, read_options
from .._validate import check_choice, check_probability
from ..errors import InputError
from ..stats import Interval
from .fit import BOOTSTRAP_REPLICATES, RATE_INTERVALS, fit_rate, resample_sets
from .proxy import proxy_check
from .result import BandRate, Convergence, SetResult, common_label
from .selfconv import MIN_RENDERS_SELF
from .stream import self_convergence
from .sets import FREQUENCY_BANDS, BudgetSet, choose_budget, read_set

__all__ = ["convergence"]


def _check_sets(sets: Sequence[BudgetSet]) -> None:
    first = sets[0]
    for s in sets[1:]:
        if (s.width, s.height) != (first.width, first.height):
            raise InputError(f"the sets differ in size: {first.path} is {first.width}x{first.height}, {s.path} is {s.width}x{s.height}")


def _self_convergence(largest: BudgetSet, ridden: Any, *, confidence: float, **read: Any) -> Any:
    """The largest set's self-convergence: from the accumulator that rode on its analysis (``ridden``), else one pass of its own."""
    if largest.renders is None or largest.n < MIN_RENDERS_SELF or largest.reference is None:
        return None
    if ridden is not None:
        return ridden.result(confidence=confidence)
    return self_convergence(largest.renders, largest.reference, confidence=confidence, **read)


def _read_sets(sets: Sequence[Any], *, reference: Any, ride: Sequence[bool], progress: Any, **read: Any) -> tuple[list[BudgetSet], list[Any]]:
    """Every set read (render folders analysed); per set, the self-convergence that rode on its analysis (where ``ride``), else ``None``.

    Self-convergence rides on the analysis (:class:`~ese_toolkit.analysis.stages.Riders`), so the largest
    folder is decoded once; a saved analysis feeds nothing (its renders are read again if at hand).
    """
    from ..analysis.stages import Riders
    from ..parallel import import_in_background

    if any(ride):
        import_in_background("scipy.special")  # the floor's interval (fit_floor), while the renders are read
    data, ridden = [], []
    for s, r in zip(sets, ride):
        riders = Riders({"selfconv": {}}) if r else None
        data.append(read_set(s, reference=reference, progress=progress, riders=riders, **read))
        ridden.append(None if riders is None else riders.results.get("selfconv"))
    return data, ridden


def _riding(n: int, self_check: bool, budgets: Sequence[float] | None) -> list[bool]:
    """Which sets carry self-convergence on their analysis: the one with the largest explicit budget, else every one (the budgets are read with them)."""
    if not self_check:
        return [False] * n
    if budgets is None or len(budgets) != n:
        return [True] * n
    last = int(np.argsort(np.asarray(budgets, dtype=np.float64), kind="stable")[-1])
    return [i == last for i in range(n)]


def convergence(
    sets: Sequence[Any],
    *,
    reference: Any = None,
    budget: str | None = None,
    budgets: Sequence[float] | None = None,
    color: str = "luminance",
    confidence: float = 0.95,
    method: str = "bootstrap-t",
    n_boot: int = BOOTSTRAP_REPLICATES,
    seed: int = 0,
    self_check: bool = True,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    workers: int | None = None,
    dask: Any = None,
    label: str | None = None,
    progress: Any = False,
    input_transfer: str | None = None,
    crop: Sequence[int] | None = None, read: ReadSpec | None = None,
) -> Convergence:
    """Measure how one algorithm converges from render sets at increasing budgets [1]_ (bootstrap intervals [2]_).

    Parameters
    ----------
    sets
        Two or more render folders, saved analyses (``ese analyze --out``) or
        :class:`~ese_toolkit.Analysis` results of one algorithm on one scene.
    reference
        The reference (path or array) of every set; ``None``: each set's own ``reference.exr``.
    budget, budgets
        ``"spp"`` or ``"time"`` (mean over each set's renders); ``None``: spp
        when every set has it, else time. Or explicit budgets, one per set.
    color, layer, channels, input_transfer, crop, read
        What is read (:func:`ese_toolkit.analyze`; or as one :class:`~ese_toolkit.spec.ReadSpec`): ``"luminance"`` or ``"rgb"``; 8-bit decoding;
        ``(x, y, w, h)`` of the data window (a saved analysis is taken as it was made).
    confidence, method, n_boot, seed
        Coverage of every interval; the bootstrap interval of the rates and ratios (a key of
        :data:`~ese_toolkit.rates.RATE_INTERVALS`), its replicates and seed (results are reproducible).
    self_check
        Also measure the self-convergence of the largest set (it rides on that set's analysis: one read of a folder).
    workers, dask, progress, label
        How the renders are read; the result's label (default: the sets' common name).

    Returns
    -------
    Convergence

    Raises
    ------
    InputError
        Fewer than 2 sets, sets of different sizes, no reference, missing budget metadata, fewer than 2 distinct budgets.

    References
    ----------
    .. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of Light Transport Algorithms. CGF 38(4), EGSR 2019.
    .. [2] B. Efron, R. Tibshirani. An Introduction to the Bootstrap, 1993.

    Examples
    --------
    >>> from ese_toolkit.render.toy import reference, render
    >>> ref = reference(16, 16)
    >>> sets = [[render("is", width=16, height=16, spp=s, seed=1000 * s + k) for k in range(32)] for s in (1, 4, 16)]
    >>> c = convergence(sets, reference=ref, budgets=[1, 4, 16], n_boot=400, self_check=False)
    >>> bool(c.beta.low < 1 < c.beta.high)
    True
    """
    check_choice("method", method, RATE_INTERVALS)
    confidence = check_probability("confidence", confidence)
    sets = list(sets)
    if len(sets) < 2:
        raise InputError(f"convergence needs render sets at 2 or more budgets; got {len(sets)}")
    read = {**read_options(read, color=color, layer=layer, channels=channels, input_transfer=input_transfer, crop=crop), "workers": workers, "dask": dask}
    data, ridden = _read_sets(sets, reference=reference, ride=_riding(len(sets), self_check, budgets), progress=progress, **read)
    _check_sets(data)
    axis, b = choose_budget(data, budget, budgets)
    order = np.argsort(b, kind="stable")
    data, b = [data[i] for i in order], b[order]
    sc = _self_convergence(data[-1], ridden[order[-1]], confidence=confidence, **read) if self_check else None
    return _result(data, b, axis, sc, confidence=confidence, method=method, n_boot=n_boot, seed=seed, label=label)


def _result(data: Sequence[BudgetSet], b: np.ndarray, axis: str, sc: Any, *, confidence: float, method: str, n_boot: int, seed: int,
            label: str | None) -> Convergence:
    """The fits (rate, bands, proxy ratios) on the sets in budget order, and the :class:`Convergence`."""
    reps = resample_sets([d.columns() for d in data], n_boot=n_boot, seed=seed)
    rate = fit_rate(b, reps, confidence=confidence, method=method)
    bands = _band_rates(b, reps, confidence=confidence, method=method)
    rows, mse_method = _set_rows(data, b, proxy_check(b, reps, confidence=confidence, method=method), confidence=confidence)
    mname = RATE_INTERVALS[method].format(b=n_boot)
    return Convergence(
        beta=Interval(rate.value, rate.low, rate.high, confidence, mname, int(sum(d.n for d in data))),
        p_rate_one=rate.p_rate_one,
        bias2=None if sc is None else sc.bias2,
        bands=tuple(bands),
        sets=tuple(rows),
        budget_axis=axis,
        log_c=rate.log_c,
        beta_se=rate.se,
        self_convergence=sc,
        label=label or common_label([d.label for d in data]),
        estimators=_estimators(mname, mse_method),
    )


def _band_rates(b: np.ndarray, reps: Any, *, confidence: float, method: str) -> list[BandRate]:
    """The rate fit of each :data:`FREQUENCY_BANDS` column (bands with no power are left out)."""
    out = []
    for c, (name, (lo, hi)) in enumerate(FREQUENCY_BANDS.items(), start=1):
        if np.all(np.isfinite(reps.mean[:, c])) and np.all(reps.mean[:, c] > 0):
            r = fit_rate(b, reps, column=c, confidence=confidence, method=method)
            out.append(BandRate(name, lo, hi, r.value, r.low, r.high, r.p_rate_one))
    return out


def _set_rows(data: Sequence[BudgetSet], b: np.ndarray, ratios: Sequence[Any], *, confidence: float) -> tuple[list[SetResult], str]:
    """One :class:`SetResult` per set (E[MSE] interval by :func:`ese_toolkit.stats.expected_mse_interval`), and that interval's method."""
    from ..stats import expected_mse_interval

    rows, method = [], ""
    for d, bb, pr in zip(data, b, ratios):
        iv = expected_mse_interval(d.mse, confidence=confidence)
        extra = {} if pr is None else {"predicted": pr.predicted, "ratio": pr.ratio, "ratio_low": pr.low, "ratio_high": pr.high}
        rows.append(SetResult(d.path, d.label, float(bb), d.n, iv.value, iv.low, iv.high, spp=d.spp, time_s=d.time_s, **extra))
        method = iv.method
    return rows, method


def _estimators(rate_method: str, mse_method: str) -> dict[str, str]:
    bands = ", ".join(f"{k} [{lo:.3g}, {hi:.3g})" for k, (lo, hi) in FREQUENCY_BANDS.items())
    return {
        "expected_mse": "E[MSE] = mean_n MSE_n per set (not time-normalised); interval: " + mse_method,
        "beta": "E[MSE] = C b^-beta by weighted least squares of log E[MSE] on log b, weights 1/Var(log E[MSE]) = n E^2 / s^2 (delta method); interval and p-value of beta = 1: " + rate_method,
        "bands": f"the same fit of each render's mean radial power in the frequency bands (cycles per pixel) {bands}",
        "proxy": "predicted = E[MSE](smallest budget) * b_smallest / b; ratio = measured / predicted; interval of log ratio by the same bootstrap",
        "efficiency": "1 / (E[MSE] * mean render time)",
        "bias2": "self-convergence of the largest set: E[MSE_k] = b^2 + v/k over disjoint k-averages, delete-one-block jackknife interval",
    }
