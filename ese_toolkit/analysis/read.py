"""Reading and validating the inputs of a run: render items, the reference, skip reasons.

This is the *read* stage shared by :func:`ese_toolkit.analysis.analyze` and the
CI gates (:mod:`ese_toolkit.gates`): one definition of what a render item is,
how it is decoded, and why it is skipped.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import check_image
from ..errors import EseError, InputError, ReadError
from .crop import crop_decoded

__all__ = [
    "Item",
    "Skip",
    "load_item",
    "load_planes",
    "validate_pixels",
    "validate_planes",
    "items_and_reference",
    "ReferenceImage",
    "read_reference",
    "read_reference_image",
    "reference_skip",
    "probe_shape",
    "first_reasons",
    "refuse_input_folder",
    "refuse_output_folder",
]


@dataclass(frozen=True)
class Item:
    """One render of a run: a file (``path``) or an array; ``skip``: why it is never read (it is the reference); ``crop``: ``(x, y, w, h)`` read of it."""

    index: int
    name: str
    path: Path | None = None
    array: np.ndarray | None = None
    skip: str | None = None
    crop: tuple[int, int, int, int] | None = None


class Skip(Exception):
    """A render left out of the run; ``str(exc)`` is the one-line reason."""


def _decode(item: Item, *, layer: str | None, channels: Sequence[str] | None, transfer: str | None = None) -> tuple[Any, float | None, int | None]:
    """``(checked array, None, None)`` for an array item, else ``(Image, time, spp)``; or ``Skip(reason)``.

    ``transfer``: how non-linear files are decoded (:func:`ese_toolkit.io.transfer.apply_transfer`);
    ``None``: they are skipped with the reason.
    """
    from ..io import read_image, render_metadata
    from ..io.transfer import apply_transfer

    if item.skip is not None:
        raise Skip(item.skip)
    if item.array is not None:
        try:
            return crop_decoded(check_image(item.name, item.array), item.crop, item.name), None, None
        except EseError as exc:
            raise Skip(str(exc)) from None
    try:
        img = apply_transfer(read_image(item.path, layer=layer, channels=channels), transfer, what=str(item.path))
    except ReadError as exc:
        raise Skip(str(exc).replace(f"{item.path}: ", "")) from None
    except Exception as exc:  # a decoder failing in an unforeseen way is still a bad file
        raise Skip(f"unreadable ({type(exc).__name__}: {exc})") from None
    try:
        img = crop_decoded(img, item.crop, item.name)
    except InputError as exc:  # the crop does not fit this render
        raise Skip(str(exc)) from None
    meta = render_metadata(item.path, img.attributes, layer=img.layer)
    return img, meta.time_s, meta.spp


def load_item(item: Item, *, layer: str | None, channels: Sequence[str] | None,
              transfer: str | None = None) -> tuple[np.ndarray, float | None, int | None]:
    """Pixels (H x W x C, float32 as decoded or float64) and metadata of one item, or ``Skip(reason)``."""
    got, t, spp = _decode(item, layer=layer, channels=channels, transfer=transfer)
    px = got if isinstance(got, np.ndarray) else got.pixels
    if px.dtype not in (np.float32, np.float64):
        px = px.astype(np.float64)
    return px, t, spp


def load_planes(item: Item, *, layer: str | None, channels: Sequence[str] | None,
                transfer: str | None = None) -> tuple[tuple[np.ndarray, ...], float | None, int | None]:
    """Like :func:`load_item`, but one C-contiguous ``H x W`` plane per channel, all of one dtype.

    The planes are what OpenEXR decodes, so an EXR render is never
    interleaved; array items are split (a copy). float32 stays float32;
    mixed or other dtypes become float64.
    """
    got, t, spp = _decode(item, layer=layer, channels=channels, transfer=transfer)
    return _planes_of(got), t, spp


def _planes_of(got: Any) -> tuple[np.ndarray, ...]:
    """The planes of a checked array or an :class:`~ese_toolkit.io.Image` as the passes use them (float32 or float64)."""
    if isinstance(got, np.ndarray):
        return tuple(np.ascontiguousarray(got[:, :, c]) for c in range(got.shape[2]))
    planes = got.planes
    kinds = {p.dtype for p in planes}
    if len(kinds) != 1 or kinds.pop() not in (np.float32, np.float64):
        planes = tuple(np.ascontiguousarray(p, dtype=np.float64) for p in planes)
    return planes


def validate_planes(planes: Sequence[np.ndarray], shape: tuple[int, int], n_channels: int | None) -> None:
    """:func:`validate_pixels` for planes (:func:`load_planes`): size, channel count, finite values."""
    from .kernel import all_finite

    h, w = planes[0].shape
    if (h, w) != tuple(shape):
        raise Skip(f"wrong size: {w}x{h}, expected {shape[1]}x{shape[0]} (width x height)")
    if n_channels is not None and len(planes) != n_channels:
        raise Skip(f"wrong channel count: {len(planes)}, expected {n_channels}")
    if all_finite(planes):
        return
    nan = sum(int(np.isnan(p).sum()) for p in planes)
    bad = sum(int((~np.isfinite(p)).sum()) for p in planes)
    raise Skip(f"non-finite values: {nan} NaN and {bad - nan} Inf samples")


def validate_pixels(px: np.ndarray, shape: tuple[int, int], n_channels: int | None) -> None:
    if px.shape[:2] != shape:
        raise Skip(f"wrong size: {px.shape[1]}x{px.shape[0]}, expected {shape[1]}x{shape[0]} (width x height)")
    if n_channels is not None and px.shape[2] != n_channels:
        raise Skip(f"wrong channel count: {px.shape[2]}, expected {n_channels}")
    if math.isfinite(float(px.sum(dtype=np.float64))):  # one fast pass; NaN and Inf propagate
        return
    bad = ~np.isfinite(px)
    if bad.any():
        nan = int(np.isnan(px).sum())
        raise Skip(f"non-finite values: {nan} NaN and {int(bad.sum()) - nan} Inf samples")


#: Why a render that is the reference is skipped, by how it was recognised.
SAME_PATH, SAME_PIXELS = "is the reference (same path)", "is the reference (same pixels)"


def reference_skip(digest: str, reference_digest: str | None) -> str | None:
    """The skip reason of a render whose :func:`~ese_toolkit.independence.pixel_digest` is the reference's, else ``None``.

    Examples
    --------
    >>> reference_skip("ab", "ab"), reference_skip("ab", "cd"), reference_skip("ab", None)
    ('is the reference (same pixels)', None, None)
    """
    return SAME_PIXELS if reference_digest is not None and digest == reference_digest else None


def items_and_reference(renders: Any, reference: Any, *, not_render: Any = None) -> tuple[list[Item], Any, dict[str, Any]]:
    """The render items, the reference (given, or found beside the renders) and what describes the input.

    A file at the path of the reference the run reads (``not_render``, when
    the caller reads it itself; else the reference given or found) is never a render: its item carries
    ``skip="is the reference (same path)"`` and is skipped and named like a broken file.
    """
    from ..io import discover_renders
    from ..io.discovery import is_pathlike

    refuse_output_folder(renders)
    info: dict[str, Any] = {}
    if isinstance(renders, np.ndarray):
        arr = renders if renders.ndim >= 3 else renders[None]
        if renders.ndim < 3:
            raise InputError(f"an array of renders must be N x H x W (x C); got shape {renders.shape}")
        items = [Item(i, f"array_{i:04d}", array=a) for i, a in enumerate(arr)]
        info["input"] = f"array of {len(items)} renders"
        return items, reference, info
    if not is_pathlike(renders) and isinstance(renders, Iterable):
        seq = renders if isinstance(renders, Sequence) else list(renders)
        if len(seq) and not is_pathlike(seq[0]):
            items = [Item(i, f"array_{i:04d}", array=np.asarray(a)) for i, a in enumerate(seq)]
            info["input"] = f"{len(items)} arrays"
            return items, reference, info
        renders = seq
    found = discover_renders(renders)
    if reference is None and found.reference is not None:
        reference = found.reference
    used = not_render if not_render is not None else reference  # the reference the run reads
    refs = {Path(str(used)).resolve()} if is_pathlike(used) else set()
    items = [Item(i, p.name, path=p.absolute(), skip=SAME_PATH if p.resolve() in refs else None) for i, p in enumerate(found.paths)]
    info["input"] = found.source
    if is_pathlike(renders) and Path(str(renders)).is_dir():
        info["input_dir"] = str(Path(str(renders)).resolve())
    dirs = {str(p.parent.resolve()) for p in found.paths}
    if len(dirs) == 1:
        info["renders_dir"] = dirs.pop()
    return items, reference, info


@dataclass(frozen=True)
class ReferenceImage:
    """The reference as a run uses it.

    Attributes
    ----------
    pixels
        ``H x W x C`` float64.
    label
        Its path, or ``"array"``.
    digest
        :func:`~ese_toolkit.independence.pixel_digest` of its planes as the
        passes would decode them as a render (so a render with this digest is the reference).
    """

    pixels: np.ndarray
    label: str
    digest: str


def read_reference_image(reference: Any, *, layer, channels, transfer: str | None = None, crop: tuple[int, int, int, int] | None = None) -> ReferenceImage:
    """Read the reference (a path or an array) and its digest; ``InputError`` naming it when it is unusable.

    ``transfer``: how a non-linear reference file is decoded (:mod:`ese_toolkit.io.transfer`);
    ``crop``: the region read (:mod:`ese_toolkit.analysis.crop`), as every render is.
    """
    from ..independence import pixel_digest
    from ..io import read_image
    from ..io.discovery import is_pathlike
    from ..io.transfer import apply_transfer

    if is_pathlike(reference):
        p = Path(str(reference))
        try:
            got: Any = apply_transfer(read_image(p, layer=layer, channels=channels), transfer, what=str(p))
        except ReadError as exc:
            raise InputError(f"unusable reference {p}: {str(exc).replace(f'{p}: ', '')}") from None
        except Exception as exc:
            raise InputError(f"unusable reference {p}: {type(exc).__name__}: {exc}") from None
        label = str(p)
    else:
        try:
            got = check_image("reference", reference)
        except EseError as exc:
            raise InputError(f"unusable reference: {exc}") from None
        label = "array"
    got = crop_decoded(got, crop, f"the reference {label}")  # the whole image when crop is None
    px = got if isinstance(got, np.ndarray) else got.pixels.astype(np.float64)
    if not np.all(np.isfinite(px)):
        raise InputError(f"unusable reference {label}: it holds NaN or Inf values")
    return ReferenceImage(px, label, pixel_digest(_planes_of(got)))


def read_reference(reference: Any, *, layer, channels, transfer: str | None = None, crop: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, str]:
    """``(pixels, label)`` of :func:`read_reference_image`."""
    ref = read_reference_image(reference, layer=layer, channels=channels, transfer=transfer, crop=crop)
    return ref.pixels, ref.label


def probe_shape(items: Sequence[Item], *, layer, channels, transfer: str | None = None) -> tuple[tuple[int, int], int]:
    """Size and channel count of the first readable render (reference-less mode)."""
    for it in items:
        try:
            px, _, _ = load_item(it, layer=layer, channels=channels, transfer=transfer)
        except Skip:
            continue
        if np.all(np.isfinite(px)):
            return px.shape[:2], px.shape[2]
    raise InputError(f"none of the {len(items)} renders could be read")


def first_reasons(skipped: dict[int, tuple[str, str]]) -> str:
    if not skipped:
        return ""
    nm, why = skipped[min(skipped)]
    more = f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else ""
    return f"; e.g. {nm}: {why}{more}"


def refuse_input_folder(out: Path, options: dict[str, Any], *, what: str = "output folder", hint: str = "choose another --out") -> None:
    o = out.resolve()
    for key in ("input_dir", "renders_dir"):
        d = options.get(key)
        if d and (o == Path(d).resolve() or Path(d).resolve() in o.parents):
            raise InputError(f"the {what} {out} is inside the input folder {d}; {hint} (inputs are never written to)")


#: Files an ``ese analyze --out`` folder always holds (with ``summary.json``).
_OUTPUT_MARKERS = ("summary.json", "options.json")


def refuse_output_folder(renders: Any) -> None:
    """Refuse an output folder of this toolkit given as renders (it holds ``summary.json``/``options.json``).

    Its ``mean.exr``, ``std.exr``, ... are results, not renders: analysing
    them gives nonsense numbers, so the run stops with one line.
    """
    from ..io.discovery import is_pathlike

    if not is_pathlike(renders):
        return
    p = Path(str(renders))
    if p.is_dir() and any((p / m).is_file() for m in _OUTPUT_MARKERS):
        raise InputError(
            f"{p} is an output folder of ese-toolkit (it holds {' and '.join(m for m in _OUTPUT_MARKERS if (p / m).is_file())}), "
            "not renders: pass the original render folder, or give the saved analysis to `ese compare` or `ese plot`"
        )
