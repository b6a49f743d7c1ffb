"""``compare`` decodes the candidate once: its bias check's pass keeps the decoded planes for its analysis.

When the candidate is a folder of renders whose reference is known before
anything is read (given, or found beside them), :func:`bias_first` runs its
bias check first, on the stream's workers (:mod:`.stream`), keeping each
chunk's decoded planes in a temporary folder; the candidate's analysis then
reads them instead of the files (``analyze(spill_dir=)``, same bits), and
:func:`release` deletes them. They go to ``/dev/shm`` when it has room
(about ``N x H x W x C x 4`` bytes, with a margin of four), else to the
temporary folder; without room anywhere the analysis decodes as before.
"""

from __future__ import annotations

import shutil
import tempfile
from concurrent.futures import Future
from typing import Any

from ..errors import EseError

__all__ = ["EarlyCheck", "bias_first", "bias_in_pool", "release"]

#: ``(renders, reference, future of the CheckResult, folder of decoded planes or None)``.
EarlyCheck = tuple[Any, Any, Future, "str | None"]


def _spill_room(renders: Any, reference: Any) -> str | None:
    """A temporary folder for the decoded planes, or ``None`` when the disk holds less than four times what they need."""
    from ..io import discover_renders, read_header

    try:
        n = len(discover_renders(renders).paths)
        dw = read_header(reference).get("dataWindow")
        need = n * int(dw[1][1] - dw[0][1] + 1) * int(dw[1][0] - dw[0][0] + 1) * 4 * 4
    except Exception:  # not an EXR reference, or an unusual folder: decode twice rather than guess
        return None
    import os

    for tmp in ("/dev/shm", tempfile.gettempdir()):  # memory first: the planes are read back within seconds
        if os.path.isdir(tmp) and os.access(tmp, os.W_OK) and need * 4 <= shutil.disk_usage(tmp).free:
            return tempfile.mkdtemp(prefix="ese-decoded-", dir=tmp)
    return None


def _known_reference(candidate: Any, reference: Any) -> Any:
    """The reference of a candidate render folder when it is known before anything is read, else ``None``."""
    from ..analysis import Analysis
    from ..io.discovery import discover_renders, is_pathlike
    from .sides import is_saved_analysis

    if isinstance(candidate, Analysis) or is_saved_analysis(candidate) or not is_pathlike(candidate):
        return None
    if reference is not None:
        return reference
    try:
        return discover_renders(candidate).reference
    except EseError:
        return None


def bias_in_pool(candidate: Any, reference: Any, *, workers: int | None, check_opts: dict[str, Any]) -> EarlyCheck | None:
    """Start a candidate render folder's bias check in one worker of the pool, to run while the sides are analysed.

    ``None`` unless its reference is known now, or when no pool can start.
    The candidate is decoded twice (by the check and by its analysis), on
    both cores at once.
    """
    from ..parallel import start, submit
    from .check import check

    ref = _known_reference(candidate, reference)
    if ref is None:
        return None
    start(workers)
    fut = submit(check, candidate, ref, **check_opts)
    return None if fut is None else (candidate, ref, fut, None)


def bias_first(candidate: Any, reference: Any, *, workers: int | None, check_opts: dict[str, Any]) -> EarlyCheck | None:
    """Check a candidate render folder for bias now, keeping its decoded planes; ``None`` unless its reference is known.

    A user error of the check (too few renders, identical renders, ...) is
    kept in the future and raised where the bias check's result is used, after
    the analyses, as when the check ran last.
    """
    from .check import check

    ref = _known_reference(candidate, reference)
    if ref is None:
        return None
    spill = _spill_room(candidate, ref)
    fut: Future = Future()
    try:
        fut.set_result(check(candidate, ref, workers=workers, spill_dir=spill, **check_opts))
    except EseError as exc:
        fut.set_exception(exc)
    return candidate, ref, fut, spill


def release(early: EarlyCheck | None) -> None:
    """Delete the decoded planes :func:`bias_first` kept."""
    if early is not None and early[3] is not None:
        shutil.rmtree(early[3], ignore_errors=True)
