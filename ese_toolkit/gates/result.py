"""The bias gate's result object (:class:`CheckResult`) and helpers shared by the gates' results."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .._json import jsonable
from ..result import Result
from .corrections import CORRECTION_NAMES
from .pixel import TESTS

__all__ = ["RULE", "VERDICTS", "LevelResult", "CheckResult", "unique_prefix", "save_failure", "input_label", "format_p", "check_output_folder"]


VERDICTS = ("unbiased", "biased", "inconclusive")


@dataclass(frozen=True, eq=False)
class LevelResult:
    """One tile level of :func:`~ese_toolkit.gates.check`: ``k x k`` tiles tested at a Bonferroni share of alpha.

    ``n_tested`` elements passed the pooled-skewness screen and were
    t-tested, ``n_constant`` constant tiles were judged by their bound,
    ``untestable`` varying tiles were too skewed; ``z`` is the two-sided
    per-test z of the share; ``skewness`` the 99th percentile of the pooled
    ``|g|``; ``renders_needed`` how many renders (at the same spp) would make
    99% of the varying tiles testable; ``coverage`` the share of the image's
    pixels this level tested (t-tested, or equal to the reference). ``p_map``
    is NaN where untested; ``t_map`` holds every varying element's t
    (descriptive where untested).
    """

    tile: int
    alpha: float
    z: float
    n_elements: int
    n_tested: int
    n_constant: int
    untestable: int
    p_value: float
    failing: int
    statistic: float
    skewness: float
    renders_needed: int | None
    p_map: np.ndarray
    p_adjusted: np.ndarray
    t_map: np.ndarray
    coverage: float = float("nan")

    @property
    def name(self) -> str:
        """``"pixels"`` or ``"KxK tiles"``."""
        return "pixels" if self.tile == 1 else f"{self.tile}x{self.tile} tiles"

    def to_dict(self) -> dict[str, Any]:
        """The level's numbers (no arrays)."""
        keys = ("tile", "alpha", "z", "n_elements", "n_tested", "n_constant", "untestable", "p_value", "failing", "statistic", "skewness", "renders_needed", "coverage")
        return {k: getattr(self, k) for k in keys}


@dataclass(frozen=True, eq=False)
class CheckResult(Result):
    """The bias test's verdict (:func:`~ese_toolkit.gates.check`).

    Attributes
    ----------
    verdict
        ``"unbiased"``, ``"biased"`` or ``"inconclusive"`` (:data:`VERDICTS`);
        ``passed`` is ``verdict == "unbiased"``.
    statistic
        The largest ``|t|`` over the tested elements of the reported level ``tile``.
    p_value
        Global p-value of "the renders are unbiased": the smallest p-value of
        any family (tile level or whole image) divided by its share of alpha
        (Bonferroni over the families), capped at 1.
    correction, alpha, test, tile
        How it was tested; ``tile`` is the level whose maps are reported
        (the most significant one, else the finest tested).
    method
        The named procedure (levels, screen, constant-region bound, image test).
    levels
        One :class:`LevelResult` per tile level.
    inconclusive_reasons
        Why the data cannot support a calibrated verdict (empty unless
        inconclusive or biased anyway); the verdict logic reads only this.
    renders_needed
        Renders (at the same spp) that would settle an inconclusive verdict.
    n_tests
        Elements tested at the reported level.
    failing, failing_share
        Rejected elements over all levels, and their share of the tested ones.
    raw_failing_share
        Share of the tested elements of the reported level with raw p < alpha
        (untestable elements are not in the denominator).
    uncovered
        Pixels that no level could test (too skewed everywhere, or constant
        and undecided by the bound).
    rejected_by
        The families that rejected (``"pixels"``, ``"KxK tiles"``,
        ``"whole image"``); empty unless biased.
    coverage
        Share of the pixels tested at each level (``"1"``, ``"2"``, ...), at
        any level (``"any"``), and the rule for untested area (``"rule"``).
    reference_precision, reference_spp
        The relative tolerance the differences were shrunk by
        (:mod:`~ese_toolkit.gates.precision`) and the reference's spp when known.
    inputs, reference_digest, toolkit_version
        What was tested (renders, reference), the reference's pixel digest
        (:func:`ese_toolkit.independence.pixel_digest`) and the toolkit version.
    messages
        What a reader needs to know (skipped renders, untestable regions, ...).
    p_map, p_adjusted, t_map
        Raw and corrected p-values of the reported level, ``H' x W' x c`` (NaN
        where untested), and the signed t of its every varying element
        (descriptive where untested: it shows where the mean is off; NaN where
        the renders do not vary).
    """

    verdict: str
    statistic: float
    p_value: float
    correction: str
    alpha: float
    n_tests: int
    failing_share: float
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
    method: str = ""
    levels: tuple[LevelResult, ...] = ()
    inconclusive_reasons: tuple[str, ...] = ()
    renders_needed: int | None = None
    uncovered: int = 0
    image_skewness: float | None = None
    image_testable: bool | None = None
    rejected_by: tuple[str, ...] = ()
    coverage: Mapping[str, Any] = field(default_factory=dict)
    reference_precision: float = 0.0
    reference_spp: float | None = None
    inputs: Mapping[str, Any] = field(default_factory=dict)
    reference_digest: str | None = None
    toolkit_version: str = ""

    @property
    def passed(self) -> bool:
        """``verdict == "unbiased"``."""
        return self.verdict == "unbiased"

    def _gate_state(self) -> tuple[bool, bool]:
        """:meth:`~ese_toolkit.result.Result.exit_code`: 1 biased, 3 inconclusive (policy ``"fail"``), else 0."""
        return self.verdict == "biased", self.verdict == "inconclusive"

    def summary_line(self) -> str:
        """One line with the reported map's level, its largest ``|t|``, the whole-image t and the global p."""
        lv = next((x for x in self.levels if x.tile == self.tile), None)
        if lv is not None and lv.n_tested:
            where = f"map at {lv.name}: {self.n_tests} tested, max |t| = {self.statistic:.3g}"
        else:
            where = f"map at {lv.name if lv is not None else 'pixels'}: no element t-tested"
        img = "" if self.image_statistic is None else f", whole-image t = {self.image_statistic:.3g}"
        return (
            f"test: {self.test}, {self.n} renders; {where}{img}; global p {format_p(self.p_value)} (alpha {self.alpha:g}); "
            f"failing share {self.failing_share:.3%}"
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON verdict (no arrays)."""
        word = "tiles" if (self.tile or 1) > 1 else "pixels"
        return jsonable(
            {
                "verdict": self.verdict,
                "passed": self.passed,
                "test": self.test,
                "test_description": TESTS[self.test],
                "method": self.method,
                "statistic": self.statistic,
                "statistic_description": f"max |t| over the tested {word}" + (f" ({self.tile}x{self.tile})" if (self.tile or 1) > 1 else ""),
                "p_value": self.p_value,
                "p_value_description": "global: smallest family p-value over its share of alpha (Bonferroni over tile levels and the whole-image test)",
                "alpha": self.alpha,
                "correction": self.correction,
                "correction_description": CORRECTION_NAMES[self.correction],
                "rule": RULE,
                "rejected_by": list(self.rejected_by),
                "coverage": dict(self.coverage),
                "reference_precision": self.reference_precision,
                "reference_spp": self.reference_spp,
                "inputs": dict(self.inputs),
                "reference_digest": self.reference_digest,
                "toolkit_version": self.toolkit_version,
                "n_renders": self.n,
                "n_reference": self.n_reference,
                "tile": self.tile,
                "n_tests": self.n_tests,
                "failing": self.failing,
                "failing_share": self.failing_share,
                "raw_failing_share": self.raw_failing_share,
                "pixel_p_value": self.pixel_p_value,
                "levels": [lv.to_dict() for lv in self.levels],
                "uncovered_pixels": self.uncovered,
                "inconclusive_reasons": list(self.inconclusive_reasons),
                "renders_needed": self.renders_needed,
                "image_test": None
                if self.image_p_value is None
                else {
                    "p_value": self.image_p_value,
                    "t": self.image_statistic,
                    "relative_bias": self.image_bias,
                    "skewness": self.image_skewness,
                    "testable": self.image_testable,
                },
                "zero_variance": {"pixels": self.zero_variance, "failing": self.zero_variance_failing},
                "skipped": [{"file": f, "reason": r} for f, r in self.skipped],
                "messages": list(self.messages),
            }
        )

    def save(self, out_dir: str | PathLike, *, prefix: str = "") -> dict[str, Path]:
        """Write ``{prefix}p_map.exr`` (raw p; ``p_adjusted.exr`` too), ``{prefix}t_map.exr`` (signed t: where the mean is off, and which way),
        ``{prefix}p_hist.png`` and ``{prefix}verdict.json``.

        The figure is drawn in a forked child while this process writes the
        maps and the JSON (:func:`ese_toolkit.plots.fork.run_split`; here,
        when it cannot fork or the child fails): the files are the same.
        """
        from ..plots.fork import run_split

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "p_map": out / f"{prefix}p_map.exr",
            "p_adjusted": out / f"{prefix}p_adjusted.exr",
            "t_map": out / f"{prefix}t_map.exr",
            "plot": out / f"{prefix}p_hist.png",
            "verdict": out / f"{prefix}verdict.json",
        }
        cost = {"plot": 1.0, "maps": 0.5 * self.p_map.size / 2e6, "verdict": 0.01}  # measured: a figure ~0.2 s, 3 maps at 2 Mpx ~0.1 s
        run_split(("plot", "maps", "verdict"), lambda part: self._write(part, paths), cost=cost.__getitem__)
        return paths

    def _write(self, parts: Any, paths: Mapping[str, Path]) -> None:
        """Write the named outputs of :meth:`save` (``"maps"``, ``"plot"``, ``"verdict"``)."""
        from ..io import write_exr
        from .plots import plot_check

        for what in parts:
            if what == "maps":
                write_exr(paths["p_map"], self.p_map)
                write_exr(paths["p_adjusted"], self.p_adjusted)
                write_exr(paths["t_map"], self.t_map if self.t_map is not None else np.full(self.p_map.shape, np.nan))
            elif what == "plot":
                plot_check(self, paths["plot"])
            else:
                self.write_json(paths["verdict"])

RULE = (
    "biased when any family rejects at its share of alpha: each tile level's elements (t-tests that pass the pooled-skewness "
    "screen, and constant tiles judged by their non-negativity bound, corrected within the level) at alpha/(2L), "
    "the whole-image mean at alpha/2; inconclusive when no family rejects but the whole-image test is too skewed to trust, "
    "more than half of the pixels are untested at every level (the same rule for every set; coverage per level in 'coverage'), "
    "or an external reason applies; else unbiased. Differences within reference_precision x |reference| are never significant; "
    "identical renders are tested as one draw against the reference's own variance, or refused"
)


def format_p(p: float) -> str:
    """A p-value's relation for a message, after ``p``: ``= 3.2e-05``, or ``< 1e-300`` when it underflowed to 0.

    Examples
    --------
    >>> format_p(0.0), format_p(3.21e-5)
    ('< 1e-300', '= 3.21e-05')
    """
    return "< 1e-300" if p < 1e-300 else f"= {p:.3g}"


def unique_prefix(out: Path, stem: str) -> str:
    """``stem_`` or ``stem-NNN_``: the first prefix no file in ``out`` starts with."""
    i = 0
    while True:
        pre = f"{stem}-{i:03d}_" if i else f"{stem}_"
        if not any(out.glob(f"{pre}*")):
            return pre
        i += 1


def _input_folders(inputs: Any) -> list[Path]:
    """The folders the inputs live in: a folder itself, a glob's folder, the folders of listed files."""
    from ..io.discovery import is_pathlike

    out: list[Path] = []
    for x in inputs:
        if x is None:
            continue
        if isinstance(x, (list, tuple)):
            out += _input_folders(x)
        elif is_pathlike(x):
            p = Path(str(x))
            p = p.parent if any(c in str(x) for c in "*?[") else p
            if p.is_dir():
                out.append(p.resolve())
            elif p.is_file():
                out.append(p.parent.resolve())
    return list(dict.fromkeys(out))


def check_output_folder(out: str | PathLike, *, inputs: Any = (), what: str = "output folder", hint: str = "choose another --out") -> Path:
    """Refuse an output folder before any work: inside a folder of the ``inputs`` (inputs are never written to), a file, or not writable.

    ``inputs``: folders, globs, files or lists of them (arrays are skipped).
    The folder is not created here.

    Raises
    ------
    InputError
        One readable line naming the folder and why.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> check_output_folder(d / "out", inputs=(d / "renders",)) == d / "out"
    True
    >>> check_output_folder(d / "out", inputs=(d,))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ese_toolkit.errors.InputError: the output folder ... is inside the input folder ...; choose another --out (inputs are never written to)
    """
    import os

    from ..errors import InputError

    o = Path(out)
    r = o.resolve()
    for d in _input_folders(inputs if isinstance(inputs, (list, tuple)) else (inputs,)):
        if r == d or d in r.parents:
            raise InputError(f"the {what} {o} is inside the input folder {d}; {hint} (inputs are never written to)")
    if o.exists() and not o.is_dir():
        raise InputError(f"the {what} {o} is a file, not a folder; {hint}")
    base = r
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"the {what} {o} cannot be written ({base} is not a writable folder); {hint}")
    return o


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
