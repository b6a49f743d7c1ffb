"""``analyze()``: from a reference and many short renders to every number of the method.

The stages live in their own modules: :mod:`.read` (render items, the
reference, skip reasons) and :mod:`.core` (the per-render kernel, the chunk
reduction, the pass runner, the :class:`Analysis` result and :func:`analyze`).
"""

from __future__ import annotations

from .core import Analysis, SkipWarning, analyze, load

__all__ = ["Analysis", "analyze", "load", "SkipWarning"]
