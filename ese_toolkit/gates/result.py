"""The bias gate's result object (:class:`CheckResult`) and helpers shared by the gates' results."""

from __future__ import annotations

import json
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .._json import jsonable
from .corrections import CORRECTION_NAMES
from .pixel import TESTS

__all__ = ["RULE", "CheckResult", "unique_prefix", "save_failure", "input_label"]


@dataclass(frozen=True, eq=False)
class CheckResult:
    """The bias test's verdict (:func:`check`).

    Attributes
    ----------
    statistic
        The largest ``|t|`` over the tested pixels (or tiles).
    p_value
        Global p-value of "the renders are unbiased": the smallest corrected
        per-pixel p-value, combined by Bonferroni with the whole-image test's
        p-value when that runs (``min(1, 2 min(p_pixels, p_image))``).
    correction, alpha, test, tile
        How it was tested.
    n_tests
        Pixels (or tiles) times channels tested.
    failing, failing_share
        Count and share of tests rejected after correction (at the alpha of
        the pixel level).
    passed
        ``p_value >= alpha``: no pixel fails after correction and the
        whole-image mean agrees with the reference's.
    messages
        What a reader needs to know (skipped renders, zero-variance pixels, ...).
    p_map, p_adjusted
        Raw and corrected p-values, ``H' x W' x c``.
    """

    statistic: float
    p_value: float
    correction: str
    alpha: float
    n_tests: int
    failing_share: float
    passed: bool
    messages: tuple[str, ...]
    p_map: np.ndarray
    p_adjusted: np.ndarray
    test: str
    tile: int | None
    n: int
    n_reference: int | None
    failing: int
    pixel_p_value: float
    raw_failing_share: float
    zero_variance: int
    zero_variance_failing: int
    image_p_value: float | None
    image_statistic: float | None
    image_bias: float | None
    skipped: tuple[tuple[str, str], ...] = ()
    t_map: np.ndarray | None = None

    @property
    def verdict(self) -> str:
        """``"unbiased"`` or ``"biased"``."""
        return "unbiased" if self.passed else "biased"

    def to_dict(self) -> dict[str, Any]:
        """The JSON verdict (no arrays)."""
        return jsonable(
            {
                "verdict": self.verdict,
                "passed": self.passed,
                "test": self.test,
                "test_description": TESTS[self.test],
                "statistic": self.statistic,
                "statistic_description": "max |t| over the tested pixels" + (" (tiles)" if self.tile else ""),
                "p_value": self.p_value,
                "alpha": self.alpha,
                "correction": self.correction,
                "correction_description": CORRECTION_NAMES[self.correction],
                "rule": RULE,
                "n_renders": self.n,
                "n_reference": self.n_reference,
                "tile": self.tile,
                "n_tests": self.n_tests,
                "failing": self.failing,
                "failing_share": self.failing_share,
                "raw_failing_share": self.raw_failing_share,
                "pixel_p_value": self.pixel_p_value,
                "image_test": None
                if self.image_p_value is None
                else {"p_value": self.image_p_value, "t": self.image_statistic, "relative_bias": self.image_bias},
                "zero_variance": {"pixels": self.zero_variance, "failing": self.zero_variance_failing},
                "skipped": [{"file": f, "reason": r} for f, r in self.skipped],
                "messages": list(self.messages),
            }
        )

    def save(self, out_dir: str | PathLike, *, prefix: str = "") -> dict[str, Path]:
        """Write ``{prefix}p_map.exr`` (raw p; ``p_adjusted.exr`` too), ``{prefix}p_hist.png`` and ``{prefix}verdict.json``."""
        from ..io import write_exr
        from .plots import plot_check

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "p_map": out / f"{prefix}p_map.exr",
            "p_adjusted": out / f"{prefix}p_adjusted.exr",
            "plot": out / f"{prefix}p_hist.png",
            "verdict": out / f"{prefix}verdict.json",
        }
        write_exr(paths["p_map"], self.p_map)
        write_exr(paths["p_adjusted"], self.p_adjusted)
        plot_check(self, paths["plot"])
        paths["verdict"].write_text(json.dumps(self.to_dict(), indent=2, ensure_ascii=False) + "\n")
        return paths


RULE = (
    "biased when the smallest corrected per-pixel p-value, or the whole-image test's p-value, "
    "is below alpha/L (L = 2 levels with the whole-image test, else 1)"
)


def unique_prefix(out: Path, stem: str) -> str:
    """``stem_`` or ``stem-NNN_``: the first prefix no file in ``out`` starts with."""
    i = 0
    while True:
        pre = f"{stem}-{i:03d}_" if i else f"{stem}_"
        if not any(out.glob(f"{pre}*")):
            return pre
        i += 1


def save_failure(result: Any, save_dir: str | PathLike, stem: str) -> None:
    """Save a failed test's data and plot in ``save_dir``, under a prefix no earlier file uses."""
    out = Path(save_dir)
    out.mkdir(parents=True, exist_ok=True)
    result.save(out, prefix=unique_prefix(out, stem))


def input_label(x: Any) -> str:
    """A file-name-safe label for an input (its folder or file name; ``"arrays"`` for arrays)."""
    from ..io.discovery import is_pathlike

    if is_pathlike(x):
        name = Path(str(x)).name
        return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "renders"
    return "arrays"
