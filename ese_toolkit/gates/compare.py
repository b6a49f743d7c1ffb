"""The regression gate, :func:`compare`: is the candidate renderer worse than the baseline?

The ratio ``E[MSE]_candidate / E[MSE]_baseline`` (or of ``E[MSE] x mean
time``, the inverse efficiency, in equal-time mode) with a studentized
bootstrap interval on the log ratio over the two independent sets
(:func:`~ese_toolkit.gates.ratio.mse_ratio_test`), a one-sided test of
"candidate worse", the Error Spectrum Ensemble bands compared band by band in
three frequency ranges, and a bias check of the candidate
(:func:`~ese_toolkit.gates.check.check`) when a reference is known.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .._json import jsonable
from .._validate import check_borders, check_choice, check_probability
from ..color import COLOR_MODES
from ..errors import EseError, InputError
from .check import check
from .plots import figure
from .ratio import N_BOOT, mse_ratio_test
from .result import CheckResult, input_label, save_failure

__all__ = ["FREQUENCY_RANGES", "CompareResult", "compare"]


#: Frequency range name -> (lo, hi) in cycles per pixel: thirds of the Nyquist
#: range 0..0.5; ``high`` includes the diagonal corner frequencies above 0.5.
FREQUENCY_RANGES: dict[str, tuple[float, float]] = {
    "low": (0.0, 1.0 / 6.0),
    "mid": (1.0 / 6.0, 1.0 / 3.0),
    "high": (1.0 / 3.0, math.inf),
}


@dataclass(frozen=True, eq=False)
class CompareResult:
    """The regression gate's verdict (:func:`compare`).

    ``ratio``, ``low``, ``high``: ``E_candidate / E_baseline`` with its
    ``confidence`` interval (``E`` = expected MSE, or expected MSE x mean
    render time when ``equal_time``); ``p_value``: one-sided p of "candidate
    worse"; ``verdict``: ``"regression"`` (``p_value < alpha``),
    ``"improvement"`` (``p_better < alpha``) or ``"pass"``; ``bands``: the
    band-by-band table; ``bias``: the candidate's :class:`CheckResult` or
    ``None``; ``failed``: what the exit code acts on (regression or biased).
    """

    ratio: float
    low: float
    high: float
    p_value: float
    verdict: str
    bands: Any
    bias: CheckResult | None
    messages: tuple[str, ...]
    p_better: float
    alpha: float
    confidence: float
    equal_time: bool
    method: str
    baseline: float
    candidate: float
    n_baseline: int
    n_candidate: int
    metric: str
    baseline_mse: np.ndarray | None = None
    candidate_mse: np.ndarray | None = None

    @property
    def failed(self) -> bool:
        """True for a regression or a biased candidate (the CI exit code 1)."""
        return self.verdict == "regression" or (self.bias is not None and not self.bias.passed)

    def worse_bands(self) -> list[str]:
        """``"band/range"`` labels whose interval lies wholly above 1."""
        b = self.bands
        return [f"{r.band}/{r.range}" for r in b.itertuples() if r.worse]

    def better_bands(self) -> list[str]:
        b = self.bands
        return [f"{r.band}/{r.range}" for r in b.itertuples() if r.better]

    def to_dict(self) -> dict[str, Any]:
        """The JSON verdict."""
        return jsonable(
            {
                "verdict": self.verdict,
                "gate": "fail" if self.failed else "pass",
                "metric": self.metric,
                "equal_time": self.equal_time,
                "ratio": self.ratio,
                "low": self.low,
                "high": self.high,
                "confidence": self.confidence,
                "p_value": self.p_value,
                "p_better": self.p_better,
                "alpha": self.alpha,
                "test": "one-sided: candidate worse (ratio > 1); " + self.method,
                "baseline": {"value": self.baseline, "n": self.n_baseline},
                "candidate": {"value": self.candidate, "n": self.n_candidate},
                "worse_bands": self.worse_bands(),
                "better_bands": self.better_bands(),
                "bands": self.bands.to_dict(orient="records"),
                "bias": None if self.bias is None else self.bias.to_dict(),
                "messages": list(self.messages),
            }
        )

    def save(self, out_dir: str | PathLike, *, prefix: str = "") -> dict[str, Path]:
        """Write ``{prefix}compare.json``, ``{prefix}bands.csv`` and ``{prefix}compare.png``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"verdict": out / f"{prefix}compare.json", "bands": out / f"{prefix}bands.csv", "plot": out / f"{prefix}compare.png"}
        paths["verdict"].write_text(json.dumps(self.to_dict(), indent=2, ensure_ascii=False) + "\n")
        self.bands.to_csv(paths["bands"], index=False)
        _plot_compare(self, paths["plot"])
        if self.bias is not None and not self.bias.passed:
            paths.update({f"bias_{k}": v for k, v in self.bias.save(out, prefix=f"{prefix}bias_").items()})
        return paths


def _is_saved(x: Any) -> bool:
    from ..io.discovery import is_pathlike

    return is_pathlike(x) and (Path(str(x)) / "summary.json").is_file() and (Path(str(x)) / "radial.npz").is_file()


def _as_analysis(x: Any, reference: Any, *, role: str, color, layer, channels, workers, messages: list[str]):
    """An Analysis with raw (not time-normalised) MSE and radial, and whether renders are at hand."""
    from ..analysis import Analysis, SkipWarning, analyze, load

    if isinstance(x, Analysis):
        an, renders = x, False
    elif _is_saved(x):
        an, renders = load(x), False
    else:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SkipWarning)
            try:
                an = analyze(x, reference, time_normalize=False, color=color, layer=layer, channels=channels, workers=workers, examples=False)
            except InputError as exc:
                raise InputError(f"{role}: {exc}") from None
        for w in caught:
            if issubclass(w.category, SkipWarning):
                messages.append(f"{role}: {w.message}")
        renders = True
    scale = float(an.options.get("time_scale") or 1.0) if an.options.get("time_normalized") else 1.0
    return an, renders, scale


def _band_values(radial: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """N x 3: mean radial power in the low, mid and high ranges of :data:`FREQUENCY_RANGES`."""
    cols = []
    for lo, hi in FREQUENCY_RANGES.values():
        sel = (freqs >= lo) & (freqs < hi)
        cols.append(radial[:, sel].mean(axis=1) if sel.any() else np.full(radial.shape[0], np.nan))
    return np.stack(cols, axis=1)


def _band_boot(mse: np.ndarray, v: np.ndarray, borders, rng: np.random.Generator, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Band x range values (point, and ``b`` bootstrap replicates re-sorting each resample by MSE)."""
    from ..ensemble import _floor_pct, band_edges, band_indices

    n = mse.size
    edges = [(_floor_pct(lo, n), _floor_pct(hi, n)) for lo, hi in band_edges(borders)]
    point = np.array([v[i].mean(axis=0) if i.size else np.full(v.shape[1], np.nan) for i in band_indices(mse, borders=borders)] + [v.mean(axis=0)])
    reps = np.empty((b, len(edges) + 1, v.shape[1]))
    step = max(1, 1_000_000 // (n * v.shape[1]))
    for s in range(0, b, step):
        e = min(b, s + step)
        idx = rng.integers(0, n, size=(e - s, n))
        order = np.argsort(mse[idx], axis=1, kind="stable")
        sv = v[np.take_along_axis(idx, order, axis=1)]  # (r, n, 3)
        for j, (a0, a1) in enumerate(edges):
            reps[s:e, j] = sv[:, a0:a1].mean(axis=1) if a1 > a0 else np.nan
        reps[s:e, -1] = sv.mean(axis=1)
    return point, reps


def _bands_table(an_b, an_c, scale_b: float, scale_c: float, tmul_b: float, tmul_c: float, *, confidence: float, seed: int, n_boot: int):
    import pandas as pd

    from ..ensemble import band_edges, band_label

    fb, fc = np.asarray(an_b.frequencies), np.asarray(an_c.frequencies)
    if fb.shape != fc.shape or not np.allclose(fb, fc):
        raise InputError("baseline and candidate have different spectrum frequencies (image size or convention differ)")
    borders = tuple(an_b.options.get("borders") or (10, 20, 50, 80, 90))
    borders = check_borders(borders)
    vb = _band_values(np.asarray(an_b.radial) / scale_b * tmul_b, fb)
    vc = _band_values(np.asarray(an_c.radial) / scale_c * tmul_c, fc)
    rng = np.random.default_rng(seed + 1)
    pb, rb = _band_boot(np.asarray(an_b.mse), vb, borders, rng, n_boot)
    pc, rc = _band_boot(np.asarray(an_c.mse), vc, borders, rng, n_boot)
    a = (1 - confidence) / 2
    labels = [band_label(lo, hi) for lo, hi in band_edges(borders)] + ["mean"]
    rows = []
    with np.errstate(divide="ignore", invalid="ignore"):
        lr = np.log(rc) - np.log(rb)
        for j, lab in enumerate(labels):
            for r, (name, (flo, fhi)) in enumerate(FREQUENCY_RANGES.items()):
                x = lr[:, j, r]
                x = x[np.isfinite(x)]
                ratio = pc[j, r] / pb[j, r] if pb[j, r] > 0 else np.nan
                lo, hi = (np.exp(np.quantile(x, [a, 1 - a])) if x.size > 10 else (np.nan, np.nan))
                rows.append(
                    {
                        "band": lab,
                        "range": name,
                        "f_lo": flo,
                        "f_hi": fhi if math.isfinite(fhi) else float(fb.max()),
                        "baseline": pb[j, r],
                        "candidate": pc[j, r],
                        "ratio": ratio,
                        "low": float(lo),
                        "high": float(hi),
                        "worse": bool(lo > 1),
                        "better": bool(hi < 1),
                    }
                )
    return pd.DataFrame(rows)


def compare(
    baseline: Any,
    candidate: Any,
    *,
    reference: Any = None,
    alpha: float = 0.01,
    equal_time: bool | None = None,
    confidence: float = 0.95,
    seed: int = 0,
    color: str = "luminance",
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    workers: int | None = None,
    n_boot: int = N_BOOT,
    save_dir: str | PathLike | None = None,
) -> CompareResult:
    """Is the candidate renderer worse than the baseline? (the regression gate).

    Each side is a render folder (analysed here against ``reference``), a
    folder saved by ``ese analyze --out`` (read with
    :func:`ese_toolkit.analysis.load`, so a baseline is analysed once and
    reused) or an :class:`~ese_toolkit.analysis.Analysis`.

    - The metric ``E`` is the expected MSE ``mean_n MSE_n``; in equal-time
      mode ``E[MSE] x mean render time`` (the inverse efficiency, so a
      renderer that is twice as noisy but four times as fast passes).
    - :func:`mse_ratio_test` gives ``E_c / E_b`` with a ``confidence``
      interval and the one-sided p-value of "candidate worse".
    - Verdict: ``"regression"`` when that p-value is below ``alpha``,
      ``"improvement"`` when the reverse one-sided p-value is, else ``"pass"``.
      The default ``alpha = 0.01`` keeps false alarms to one CI run in a
      hundred for an unchanged renderer.
    - The ESE bands (renders sorted by MSE, percentile bands [1]_) are
      compared band by band in three frequency ranges
      (:data:`FREQUENCY_RANGES`): the ratio of mean radial power with a
      percentile-bootstrap interval that re-sorts each resample; a
      band/range is ``worse`` when its interval lies above 1. These are
      descriptive (uncorrected), they say where the change is, not whether
      it counts.
    - With a reference (given, or found beside the candidate's renders) the
      candidate is also checked for bias with :func:`check` at ``alpha``.

    Parameters
    ----------
    baseline, candidate
        Render folders, saved analysis folders, or Analysis objects.
    reference
        Reference image used to analyse render folders and for the bias
        check. Without one, a render folder's own ``reference.exr`` is used,
        else the mean of its renders (then MSE is variance only and bias is
        invisible; the messages say so).
    alpha
        Level of the one-sided test (and of the bias check).
    equal_time
        Compare ``E[MSE] x mean time``. ``None``: when both sets know every
        render's time.
    confidence
        Coverage of the ratio's and the bands' intervals.
    seed
        Bootstrap seed (results are reproducible).
    color, layer, channels, workers
        Passed to :func:`ese_toolkit.analysis.analyze` for render folders.
    n_boot
        Bootstrap replicates.
    save_dir
        When given and the gate fails, write the JSON verdict, the band
        table and a plot there (names prefixed with the candidate's name and
        a counter).

    Returns
    -------
    CompareResult

    References
    ----------
    .. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error
       of Light Transport Algorithms. CGF 38(4), EGSR 2019.

    Examples
    --------
    >>> from ese_toolkit.analysis import analyze
    >>> rng = np.random.default_rng(0)
    >>> ref = np.ones((16, 16))
    >>> base = analyze(ref + rng.normal(0, 0.1, (30, 16, 16)), ref, workers=1, examples=False)
    >>> cand = analyze(ref + rng.normal(0, 0.2, (30, 16, 16)), ref, workers=1, examples=False)
    >>> r = compare(base, cand, n_boot=1000)
    >>> r.verdict, round(r.ratio, 1)
    ('regression', 4.0)
    """
    alpha = check_probability("alpha", alpha)
    confidence = check_probability("confidence", confidence)
    check_choice("color", color, COLOR_MODES)
    if equal_time is not None and not isinstance(equal_time, (bool, np.bool_)):
        raise InputError(f"equal_time must be True, False or None; got {equal_time!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an integer; got {seed!r}")
    channels = tuple(channels) if channels is not None else None
    messages: list[str] = []
    opts = {"color": color, "layer": layer, "channels": channels, "workers": workers, "messages": messages}
    an_b, _, scale_b = _as_analysis(baseline, reference, role="baseline", **opts)
    an_c, cand_renders, scale_c = _as_analysis(candidate, reference, role="candidate", **opts)
    if (an_b.width, an_b.height) != (an_c.width, an_c.height):
        raise InputError(f"baseline is {an_b.width}x{an_b.height} but candidate is {an_c.width}x{an_c.height}")
    for key in ("convention", "color", "relative"):
        vb, vc = an_b.options.get(key), an_c.options.get(key)
        if vb != vc:
            raise InputError(f"baseline and candidate were analysed with different {key}: {vb!r} vs {vc!r}")
    rl_b = an_b.options.get("reference") == "mean of the renders"
    rl_c = an_c.options.get("reference") == "mean of the renders"
    if rl_b != rl_c:
        messages.append("one set's MSE is against a reference, the other's against the mean of its own renders: the ratio mixes MSE with variance")
    elif rl_b:
        messages.append("no reference: each set's MSE is against the mean of its own renders (variance only; bias is invisible)")

    mb = np.asarray(an_b.mse) / scale_b
    mc = np.asarray(an_c.mse) / scale_c
    tb, tc = np.asarray(an_b.time_s, dtype=float), np.asarray(an_c.time_s, dtype=float)
    known_b = tb.size == mb.size and bool(np.all(np.isfinite(tb)) and np.all(tb > 0))
    known_c = tc.size == mc.size and bool(np.all(np.isfinite(tc)) and np.all(tc > 0))
    if equal_time is None:
        equal_time = known_b and known_c
        if equal_time:
            messages.append(f"equal-time comparison (automatic: both sets know their render times): metric E[MSE] x mean time; mean times {tb.mean():.4g} s vs {tc.mean():.4g} s")
        else:
            which = " and ".join(nm for nm, k in (("baseline", known_b), ("candidate", known_c)) if not k)
            messages.append(f"equal-sample comparison: render times unknown for the {which} (equal-time needs both)")
    elif equal_time:
        if not (known_b and known_c):
            which = " and ".join(nm for nm, k in (("baseline", known_b), ("candidate", known_c)) if not k)
            raise InputError(f"equal_time needs every render's time; unknown for the {which}")
        messages.append(f"equal-time comparison: metric E[MSE] x mean time; mean times {tb.mean():.4g} s vs {tc.mean():.4g} s")
    else:
        messages.append("equal-sample comparison (equal_time off): metric E[MSE]")
    equal_time = bool(equal_time)
    rt = mse_ratio_test(mb, mc, baseline_time=tb if equal_time else None, candidate_time=tc if equal_time else None, confidence=confidence, seed=seed, n_boot=n_boot)
    if rt.p_worse < alpha:
        verdict = "regression"
    elif rt.p_better < alpha:
        verdict = "improvement"
    else:
        verdict = "pass"
    bands = _bands_table(
        an_b, an_c, scale_b, scale_c, tb.mean() if equal_time else 1.0, tc.mean() if equal_time else 1.0, confidence=confidence, seed=seed, n_boot=n_boot
    )
    metric = "E[MSE] x mean time" if equal_time else "E[MSE]"
    messages.insert(
        0,
        f"{verdict}: {metric} ratio candidate/baseline = {rt.ratio:.4g}, {confidence:.0%} interval [{rt.low:.4g}, {rt.high:.4g}], "
        f"one-sided p(worse) = {rt.p_worse:.3g} at alpha = {alpha:g}",
    )
    worse = [f"{r.band}/{r.range}" for r in bands.itertuples() if r.worse and r.band != "mean"]
    if worse:
        messages.append("worse in (percentile band/frequency range): " + ", ".join(worse))
    for nm, n in (("baseline", rt.n_baseline), ("candidate", rt.n_candidate)):
        if n < 20:
            messages.append(f"the {nm} has only {n} renders: the bootstrap interval is rough below ~20")

    # Bias of the candidate ---------------------------------------------------------
    bias = None
    ref = reference
    if ref is None and cand_renders:
        from ..io.discovery import discover_renders, is_pathlike

        if is_pathlike(candidate):
            try:
                ref = discover_renders(candidate).reference
            except EseError:
                ref = None
    if ref is None and not cand_renders:
        label = an_c.options.get("reference")
        if label and label not in ("mean of the renders", "array") and Path(str(label)).is_file():
            ref = label
    if ref is not None:
        src = candidate if cand_renders else an_c
        bias = check(src, ref, alpha=alpha, color=color, layer=layer, channels=channels)
        messages.append(("candidate unbiased" if bias.passed else "candidate BIASED") + f" against the reference (bias check: p = {bias.p_value:.3g}, {bias.failing} pixels fail)")
    else:
        messages.append("no reference known: the candidate was not checked for bias")
    result = CompareResult(
        ratio=rt.ratio,
        low=rt.low,
        high=rt.high,
        p_value=rt.p_worse,
        verdict=verdict,
        bands=bands,
        bias=bias,
        messages=tuple(messages),
        p_better=rt.p_better,
        alpha=alpha,
        confidence=confidence,
        equal_time=equal_time,
        method=rt.method,
        baseline=rt.baseline,
        candidate=rt.candidate,
        n_baseline=rt.n_baseline,
        n_candidate=rt.n_candidate,
        metric=metric,
        baseline_mse=mb * (tb.mean() if equal_time else 1.0),
        candidate_mse=mc * (tc.mean() if equal_time else 1.0),
    )
    if save_dir is not None and result.failed:
        save_failure(result, save_dir, f"compare-{input_label(candidate) if not hasattr(candidate, 'name') else input_label(candidate.name)}")
    return result


def _plot_compare(result: CompareResult, path: Path) -> None:
    fig = figure(11, 4)
    ax1, ax2 = fig.subplots(1, 2)
    data = [d for d in (result.baseline_mse, result.candidate_mse) if d is not None]
    if len(data) == 2:
        ax1.boxplot(data, showmeans=True)
        ax1.set_xticks([1, 2], ["baseline", "candidate"])
        ax1.set_yscale("log")
        ax1.set_ylabel("MSE per render" + (" x mean time" if result.equal_time else ""))
    ax1.set_title(f"{result.verdict}: ratio {result.ratio:.3g} [{result.low:.3g}, {result.high:.3g}]")
    b = result.bands
    labels = list(dict.fromkeys(b["band"]))
    x = np.arange(len(labels))
    for r, (name, color) in enumerate(zip(FREQUENCY_RANGES, ("#4477aa", "#228833", "#ee6677"))):
        sub = b[b["range"] == name].set_index("band").loc[labels]
        y = sub["ratio"].to_numpy(dtype=float)
        err = np.vstack([y - sub["low"].to_numpy(dtype=float), sub["high"].to_numpy(dtype=float) - y])
        ax2.errorbar(x + (r - 1) * 0.2, y, yerr=np.abs(err), fmt="o", color=color, label=f"{name} frequencies", capsize=3)
    ax2.axhline(1, color="k", lw=1, ls="--")
    ax2.set_yscale("log")
    ax2.set_xticks(x, labels)
    ax2.set_xlabel("ESE band (MSE percentiles)")
    ax2.set_ylabel("power ratio candidate / baseline")
    ax2.legend(fontsize=8)
    fig.savefig(path, dpi=100)
