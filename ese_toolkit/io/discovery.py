"""Turning a folder, a glob or a list into the renders to analyse.

A folder contributes its image files, sorted by name; other files (sidecars,
logs) are ignored. A folder in the layout ``ese render`` writes
(``reference.exr`` beside ``renders/``) is read as it is: the renders come from
``renders/`` and, unless another is given, the reference is ``reference.exr``.
A flat folder's one ``reference.<ext>`` among other images is found as the
reference too (and, being the reference, is never analysed as a render).
"""

from __future__ import annotations

import glob as _glob
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["IMAGE_EXTENSIONS", "RenderSet", "discover_renders", "is_pathlike"]

#: File endings taken from a folder.
IMAGE_EXTENSIONS = (".exr", ".pfm", ".hdr", ".tif", ".tiff", ".png")


@dataclass(frozen=True)
class RenderSet:
    """What :func:`discover_renders` found.

    ``paths`` are in input order (folders: by name); ``reference`` is the
    reference found beside a render folder (or as its one ``reference.<ext>``
    among the images, which stays in ``paths``), if any; ``source`` describes the input.
    """

    paths: tuple[Path, ...]
    reference: Path | None
    source: str


def is_pathlike(x: Any) -> bool:
    return isinstance(x, (str, PathLike))


def _images_in(folder: Path) -> list[Path]:
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")),
        key=lambda p: p.name,
    )


def discover_renders(renders: str | PathLike | Sequence[str | PathLike]) -> RenderSet:
    """Find the render files of ``renders``: a folder, a glob pattern, or a list of paths.

    Raises
    ------
    InputError
        A missing folder, a folder or glob with no image files, or an empty list.
    """
    if is_pathlike(renders):
        text = str(renders)
        p = Path(text)
        if p.is_dir():
            here = _images_in(p)
            if (p / "renders").is_dir() and all(q.stem == "reference" for q in here):
                ref = p / "reference.exr"
                paths = _images_in(p / "renders")
                if not paths:
                    raise InputError(f"no image files in {p / 'renders'}")
                return RenderSet(tuple(paths), ref if ref.is_file() else None, str(p))
            paths = here
            if not paths:
                raise InputError(f"no image files ({', '.join(IMAGE_EXTENSIONS)}) in {p}")
            named = [q for q in paths if q.stem.lower() == "reference"]
            return RenderSet(tuple(paths), named[0] if len(named) == 1 and len(paths) > 1 else None, str(p))
        if any(c in text for c in "*?["):
            paths = sorted((Path(m) for m in _glob.glob(text) if Path(m).is_file()), key=lambda q: q.name)
            if not paths:
                raise InputError(f"no files match {text}")
            return RenderSet(tuple(paths), None, text)
        if p.is_file():
            raise InputError(f"expected a folder, a glob or a list of render files; got the single file {p}")
        raise InputError(f"no such folder: {p}")
    if isinstance(renders, Iterable):
        items = list(renders)
        if not items:
            raise InputError("the list of renders is empty")
        if not all(is_pathlike(x) for x in items):
            raise InputError("a list of renders must hold only paths (or only arrays)")
        if not any(Path(x).is_file() for x in items):  # one missing file among good ones is skipped and named later
            more = f" (and {len(items) - 1} more: none of the listed files exists)" if len(items) > 1 else ""
            raise InputError(f"no such file: {items[0]}{more}")
        return RenderSet(tuple(Path(x) for x in items), None, f"{len(items)} listed files")
    raise InputError(f"renders must be a folder, a glob, a list of paths or of arrays; got {type(renders).__name__}")

