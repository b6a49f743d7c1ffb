r"""CI gates for renderer changes: a bias test (:func:`check`) and a regression test (:func:`compare`).

Both take sets of short independent renders (folders, globs, lists of paths or
of arrays) and return frozen result objects; the CLI commands ``ese check``
and ``ese compare`` only format them and turn them into exit codes.

Modules: :mod:`.pixel` (streaming per-element moments, tiles, t-tests),
:mod:`.image` (whole-image tests), :mod:`.corrections` (multiple testing),
:mod:`.result` (:class:`CheckResult`), :mod:`.check` (:func:`check`),
:mod:`.ratio` (:func:`mse_ratio_test`), :mod:`.compare` (:func:`compare`),
:mod:`.sequential` (alpha spending over repeated looks, ``--sequential``),
:mod:`.plots`.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
.. [2] A. Jung, J. Hanika, C. Dachsbacher. Detecting Bias in Monte Carlo
   Renderers using Welch's t-test. JCGT 9(2), 2020.
"""

from __future__ import annotations

from .check import check
from .compare import FREQUENCY_RANGES, INCONCLUSIVE_POLICIES, CompareResult, compare
from .corrections import CORRECTIONS, correct
from .pixel import TESTS, PixelMoments, tile_means
from .stream import pixel_moments
from .ratio import COMPARE_VERDICTS, RatioTest, SideTail, mse_ratio_test, ratio_verdict, shape_test, side_tail
from .result import VERDICTS, CheckResult, LevelResult
from .sequential import SPENDING, SequentialState, load_state, spend

__all__ = [
    "SPENDING",
    "SequentialState",
    "load_state",
    "spend",
    "CORRECTIONS",
    "TESTS",
    "FREQUENCY_RANGES",
    "PixelMoments",
    "VERDICTS",
    "CheckResult",
    "LevelResult",
    "RatioTest",
    "CompareResult",
    "pixel_moments",
    "tile_means",
    "correct",
    "check",
    "mse_ratio_test",
    "compare",
    "COMPARE_VERDICTS",
    "INCONCLUSIVE_POLICIES",
    "SideTail",
    "ratio_verdict",
    "shape_test",
    "side_tail",
]
