"""Evaluation and tables for ``calibrate_suite.py``: verdicts per scene and seed set, power, false-alarm causes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ese_toolkit.gates import check
from ese_toolkit.gates.pixel import tile_means

__all__ = ["SceneRow", "evaluate_scene", "classify", "print_tables", "LUMA"]

#: Rec. 709 luminance weights (the toolkit's, and Mitsuba's XYZ ``Y``).
LUMA = np.array([0.212671, 0.715160, 0.072169])
#: Columns: the reference as exact, and with its variance (Welch).
COLUMNS = ("exact", "welch")
#: Image-mean change from which a depth cut must be caught.
CUT_MIN = 0.03


@dataclass
class SceneRow:
    """One scene's verdicts: ``null[col]`` per seed set, ``dark[col]``, ``cut[col]``; ``alarms``: (set, col, cause)."""

    name: str
    size: int
    spp: int
    null: dict[str, list[str]] = field(default_factory=dict)
    dark: dict[str, list[str]] = field(default_factory=dict)
    cut: dict[str, str] = field(default_factory=dict)
    cut_change: float | None = None
    alarms: list[tuple[int, str, str]] = field(default_factory=list)


def _luma(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, np.float64) @ LUMA


def _check(renders: np.ndarray, data: dict[str, Any], col: str, alpha: float, precision: float | None, rule: str | bool = True) -> Any:
    kw = {"screen": rule} if precision is None else {"reference_precision": precision, "screen": rule}
    if col == "exact":
        return check(renders, data["ref"], alpha=alpha, **kw)
    return check(renders, data["ref"], alpha=alpha, reference_std=data["std"][:, :, None], reference_n=data["ref_spp"], **kw)


def classify(res: Any, renders: np.ndarray, data: dict[str, Any], spp: int) -> str:
    """Why a biased verdict on an unbiased set: ``precision``, ``tail``, ``image`` or ``other`` (joined by ``+``).

    At each rejecting level, each failing element is ``precision`` when its
    renders agree to 1e-6 relative and differ from the reference by no more
    than the reference's float32 accumulation (``spp * 2**-24`` relative);
    ``tail`` when the renders' mean is below the reference and their
    variance is under half what the reference's per-sample variance implies.
    """
    y = _luma(renders)[..., None]
    ref = _luma(data["ref"])[..., None]
    var_px = (data["std"].astype(np.float64) ** 2 / spp)[..., None]
    causes: set[str] = set()
    for lv in res.levels:
        if not lv.p_value < lv.alpha:
            continue
        k = lv.tile
        tm = np.stack([tile_means(r, k) for r in y])
        m, v = tm.mean(axis=0), tm.var(axis=0, ddof=1)
        r = tile_means(ref, k)
        pred = tile_means(var_px, k) / (k * k)  # a render's tile-mean variance (independent pixels; sides are multiples of k)
        for idx in zip(*np.nonzero(np.nan_to_num(lv.p_adjusted, nan=1.0) < lv.alpha)):
            mm, vv, rr, pp = m[idx], v[idx], r[idx], pred[idx]
            if vv <= (1e-6 * abs(mm)) ** 2 and abs(mm - rr) <= data["ref_spp"] * 2.0**-24 * max(abs(rr), 1e-30):
                causes.add("precision")
            elif mm < rr and vv < 0.5 * pp:
                causes.add("tail")
            else:
                causes.add("other")
    return "+".join(sorted(causes)) or "image"


def _letter(res: Any) -> str:
    return {"unbiased": "U", "biased": "B", "inconclusive": "I"}[res.verdict]


def evaluate_scene(name: str, data: dict[str, Any], *, alpha: float, sets: int, cut: bool, precision: float | None = None,
                   rule: str | bool = True) -> SceneRow:
    """Every check of one scene (null sets, 1%-dark emitters, depth cut), both columns (``precision``: ``reference_precision``; ``rule``: the screen's)."""
    from suite_scenes import SCENES, spp_for

    sc = SCENES[name]
    row = SceneRow(name, sc.size, spp_for(sc.size))
    for col in COLUMNS:
        row.null[col], row.dark[col] = [], []
        for s, renders in enumerate(data["sets"][:sets]):
            res = _check(renders, data, col, alpha, precision, rule)
            row.null[col].append(_letter(res))
            if res.verdict == "biased":
                row.alarms.append((s, col, classify(res, renders, data, row.spp)))
            row.dark[col].append(_letter(_check(renders * np.float32(0.99), data, col, alpha, precision, rule)))
        if cut and data["cut"] is not None:
            row.cut[col] = _letter(_check(data["cut"], data, col, alpha, precision, rule))
    if cut and data["cut"] is not None:
        row.cut_change = float(_luma(data["cut"]).mean() / _luma(data["ref"]).mean() - 1.0)
    return row


def _rate(k: int, n: int) -> str:
    return f"{k}/{n} ({k / n:.1%})" if n else "0/0"


def print_tables(rows: list[SceneRow], *, alpha: float) -> None:
    """The per-scene table, the summary against the issue's targets, and the false alarms' causes."""
    print("\n| scene | size | spp | exact | Welch | 1% dark: exact | 1% dark: Welch | depth cut: mean | cut: exact | cut: Welch |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ch = "" if r.cut_change is None else f"{r.cut_change:+.1%}"
        print(f"| {r.name} | {r.size} | {r.spp} | {' '.join(r.null['exact'])} | {' '.join(r.null['welch'])} | "
              f"{' '.join(r.dark['exact'])} | {' '.join(r.dark['welch'])} | {ch} | {r.cut.get('exact', '')} | {r.cut.get('welch', '')} |")
    print("\n| column | scene runs | biased (target <= 2 alpha) | inconclusive (target <= 10%) | 1% dark caught: scene runs | scenes caught in every set (target >= 80%) | cuts >= 3% caught |")
    print("|---|---|---|---|---|---|---|")
    for col in COLUMNS:
        v = [x for r in rows for x in r.null[col]]
        d = [x for r in rows for x in r.dark[col]]
        ds = sum(all(x == "B" for x in r.dark[col]) for r in rows)
        cuts = [r for r in rows if r.cut_change is not None and abs(r.cut_change) >= CUT_MIN]
        cc = sum(r.cut.get(col) == "B" for r in cuts)
        print(f"| {col} | {len(v)} | {_rate(v.count('B'), len(v))} | {_rate(v.count('I'), len(v))} | {_rate(d.count('B'), len(d))} | "
              f"{_rate(ds, len(rows))} | {_rate(cc, len(cuts))} |")
    alarms = [(r.name, s, col, cause) for r in rows for s, col, cause in r.alarms]
    print(f"\nfalse alarms ({len(alarms)}; U/B/I = unbiased/biased/inconclusive, alpha = {alpha}):")
    for name, s, col, cause in alarms:
        print(f"  {name} set {s} {col}: {cause}")
    inc = [(r.name, col, i) for r in rows for col in COLUMNS for i, x in enumerate(r.null[col]) if x == "I"]
    if inc:
        print("inconclusive: " + ", ".join(f"{n} set {i} {c}" for n, c, i in inc))
