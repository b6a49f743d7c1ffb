"""``analyze()``: from a reference and many short renders to every number of the method.

The stages live in their own modules, in the order a render meets them:
:mod:`.read` (render items, the reference, skip reasons), :mod:`.kernel`
(one render's error image and spectrum terms), :mod:`.reduce` (chunk
results and their mergeable accumulators), :mod:`.runner` (a pass over all
chunks, with its cache and crash recovery), :mod:`.result` (the
:class:`Analysis` with save and load) and :mod:`.core` (:func:`analyze`).
"""

from __future__ import annotations

from .core import SkipWarning, analyze
from .result import Analysis
from .saved import load

__all__ = ["Analysis", "analyze", "load", "SkipWarning"]
