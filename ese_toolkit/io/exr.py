"""EXR through OpenEXR 3.x: single- and multi-part, layered channel names, half and float."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from os import PathLike
from typing import Any

import numpy as np

from ..errors import ReadError
from .image import Image, select_group

__all__ = ["read_exr", "read_exr_header", "read_exr_layers", "write_exr", "LOSSY_COMPRESSIONS", "WRITE_COMPRESSIONS"]

#: OpenEXR compressions that lose information, -> the pixel types they are lossy for.
#: DWAA/DWAB quantise in a DCT basis (half and float); B44/B44A compress half
#: channels only (float channels are stored as they are); PXR24 rounds float
#: to 24 bits (half is stored losslessly).
LOSSY_COMPRESSIONS: dict[str, frozenset[str]] = {
    "DWAA": frozenset({"half", "float"}),
    "DWAB": frozenset({"half", "float"}),
    "B44": frozenset({"half"}),
    "B44A": frozenset({"half"}),
    "PXR24": frozenset({"float"}),
}


#: Lossless compressions :func:`write_exr` writes, with what they cost and gain on float32 render statistics
#: (``benchmarks/bench_outputs.py``; ``docs/benchmarks.md``, "Writing the outputs"): ``NO`` (a copy), ``RLE`` (runs of
#: equal bytes after OpenEXR's byte split and predictor: constant regions such as a black background, about 3 ms/MB),
#: ``ZIPS``/``ZIP`` (zlib per 1 or 16 lines: 1-6 % more on noisy pixels, 8-13 ms/MB), ``PIZ`` (wavelet + Huffman, 28-50 ms/MB).
WRITE_COMPRESSIONS = ("NO", "RLE", "ZIPS", "ZIP", "PIZ")


def _split(name: str) -> tuple[str, str]:
    layer, _, base = name.rpartition(".")
    return layer, base


def _plain(value: Any) -> Any:
    """Header values as JSON-friendly Python values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return str(value)


def _groups(parts: Sequence[tuple[str, Sequence[str]]]) -> tuple[dict[str, list[str]], dict[str, tuple[int, str]]]:
    """Layer key -> base names, and layer key -> (part index, prefix), from ``(part name, channel names)``.

    A single part's keys are the channel prefixes (``""``, ``ViewLayer.Combined``);
    several parts' keys are ``part/prefix``, or just the part name when the
    prefix is empty or the part's own name (Blender names each part after its
    layer), so no name is repeated.
    """
    groups: dict[str, list[str]] = {}
    where: dict[str, tuple[int, str]] = {}
    multi = len(parts) > 1
    for i, (name, channels) in enumerate(parts):
        pname = name or f"part{i}"
        for full in channels:
            layer, base = _split(full)
            key = (f"{pname}/{layer}" if layer and layer != pname else pname) if multi else layer
            groups.setdefault(key, []).append(base)
            where[key] = (i, layer)
    return groups, where


def _compression(header: Mapping[str, Any]) -> str:
    """``DWAA``, ``ZIP``, ``NO``, ... from an OpenEXR header."""
    c = header.get("compression")
    name = getattr(c, "name", None) or str(c or "")
    return name.rpartition(".")[2].removesuffix("_COMPRESSION")


def read_exr_layers(path: str | PathLike) -> tuple[dict[str, list[str]], str]:
    """Layer key -> base channel names, and the compression, from the headers only (no pixels decoded)."""
    import OpenEXR

    _check_magic(path)
    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            parts = [(p.name(), [c.name for c in p.header.get("channels", ())]) for p in f.parts]
            compression = _compression(f.parts[0].header)
    except Exception as exc:  # OpenEXR raises RuntimeError/ValueError/... for bad files
        raise ReadError(f"not a readable EXR file ({_reason(exc)})") from None
    return _groups(parts)[0], compression


@contextlib.contextmanager
def _captured_output() -> Iterator[list[str]]:
    """Capture what the OpenEXR C++ library prints on fds 1 and 2 (warnings on corrupt files).

    The captured lines are appended to the yielded list, so they can become the
    one-line reason instead of noise on the console.
    """
    lines: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved = []
    try:
        tmp = tempfile.TemporaryFile(mode="w+b")
        for fd in (1, 2):
            saved.append((fd, os.dup(fd)))
            os.dup2(tmp.fileno(), fd)
    except OSError:  # no real fds (embedded interpreters): do not capture
        for fd, old in saved:
            os.dup2(old, fd)
            os.close(old)
        yield lines
        return
    try:
        yield lines
    finally:
        for fd, old in saved:
            os.dup2(old, fd)
            os.close(old)
        tmp.seek(0)
        lines.extend(ln.strip() for ln in tmp.read().decode(errors="replace").splitlines() if ln.strip())
        tmp.close()


def read_exr_header(path: str | PathLike) -> dict[str, Any]:
    """The first part's header attributes, without reading pixels."""
    import OpenEXR

    _check_magic(path)
    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            return {k: _plain(v) for k, v in f.header().items() if k != "channels"}
    except Exception as exc:  # OpenEXR raises RuntimeError/ValueError/... for bad files
        raise ReadError(f"not a readable EXR file ({_reason(exc)})") from None


_MAGIC = b"\x76\x2f\x31\x01"


def _check_magic(path: str | PathLike) -> None:
    """A one-line reason for files that are not EXR at all (OpenEXR's own says "Unable to open")."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise ReadError(f"cannot read the file ({exc.strerror})") from None
    if len(head) < 4:
        raise ReadError(f"not an EXR file ({'empty' if not head else 'only ' + str(len(head)) + ' bytes'})")
    if head != _MAGIC:
        raise ReadError("not an EXR file (no OpenEXR magic number at its start)")


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[-1] if text else type(exc).__name__


def read_exr(
    path: str | PathLike,
    *,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    threads: int = 1,
) -> Image:
    """Read the chosen layer and channels of an EXR file.

    Parameters
    ----------
    path
        The file.
    layer
        A layer prefix (``ViewLayer.Combined``) or a part name; ``None`` picks
        the default (see :func:`ese_toolkit.io.image.select_group`).
    channels
        Base channel names within the layer, e.g. ``("R", "G", "B")``.
    threads
        OpenEXR decoding threads (files the fast path takes,
        :mod:`.exr_scanline`, are decoded in the calling thread).

    Notes
    -----
    Single-part scanline ``ZIP`` files are decoded by :mod:`.exr_scanline`
    (libdeflate and a C kernel, the same bits as OpenEXR's, about 10 % less
    CPU); every other file, and any file that path finds inconsistent, by
    ``OpenEXR.File``.
    """
    import OpenEXR

    fast = _read_fast(path, layer=layer, channels=channels)
    if fast is not None:
        return fast
    what = str(path)
    _check_magic(path)
    with _captured_output() as noise:
        try:
            f = OpenEXR.File(str(path), separate_channels=True, num_threads=threads)
            error = None
        except Exception as exc:
            error = _reason(exc)
    if error is not None:
        raise ReadError(f"not a readable EXR file ({error})")
    with f:
        groups, where = _groups([(p.name(), list(p.channels or ())) for p in f.parts])
        if not groups or any(part.channels is None or len(part.channels) == 0 for part in f.parts):
            detail = next((ln for ln in noise if "EXR_ERR" in ln or "corrupt" in ln.lower()), noise[-1] if noise else "no channel data")
            raise ReadError(f"truncated or corrupt pixel data ({detail.replace(what + ': ', '')})")
        key, names = select_group(groups, layer=layer, channels=channels, what=what)
        part_index, prefix = where[key]
        part = f.parts[part_index]
        chans = part.channels
        arrays = []
        for base in names:
            full = f"{prefix}.{base}" if prefix else base
            ch = chans[full]
            if ch.xSampling != 1 or ch.ySampling != 1:
                raise ReadError(f"{what}: channel {full} is subsampled, which is not supported")
            if ch.pixels is None:
                raise ReadError(f"{what}: channel {full} has no pixel data")
            arrays.append(ch.pixels)
        dw = part.header.get("dataWindow")
        origin = (int(dw[0][0]), int(dw[0][1])) if dw is not None else (0, 0)
        fields = _header_fields(part.header)  # (inside: the header is emptied when the file closes)
    return _image(arrays, names, key, origin, fields)


def _header_fields(header: Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """``(attributes, compression)`` of an OpenEXR header, as :class:`Image` keeps them."""
    return {k: _plain(v) for k, v in header.items() if k != "channels"}, _compression(header)


def _image(arrays: Sequence[np.ndarray], names: Sequence[str], key: str, origin: tuple[int, int], fields: tuple[dict[str, Any], str]) -> Image:
    """An :class:`Image` from the chosen channels as stored (half and uint become float32; the stored types are named)."""
    stored = {_PIXEL_TYPES.get(a.dtype.kind + str(a.dtype.itemsize), str(a.dtype)) for a in arrays}
    planes = tuple(a if a.dtype == np.float64 else np.asarray(a, dtype=np.float32) for a in arrays)
    attrs, compression = fields
    return Image(planes=planes, channels=tuple(names), layer=key, origin=origin, attributes=attrs,
                 pixel_type="+".join(sorted(stored)), compression=compression)


def _read_fast(path: str | PathLike, *, layer: str | None, channels: Sequence[str] | None) -> Image | None:
    """:func:`read_exr` through :mod:`.exr_scanline` (single-part scanline ZIP files); ``None``: use OpenEXR.

    The header attributes come from OpenEXR (``header_only``), so they are
    the slow path's exactly; only the pixels are decoded here.
    """
    import OpenEXR

    from .exr_scanline import decode_scanlines, read_scanline_file

    try:
        got = read_scanline_file(path)
        if got is None:
            return None
        data, layout = got
        with OpenEXR.File(str(path), header_only=True) as ef:  # (the header is only valid while it is open)
            pname, fields = ef.parts[0].name(), _header_fields(ef.header())
    except Exception:  # anything odd: OpenEXR reads it and gives the reason
        return None
    groups, where = _groups([(pname, [n for n, _ in layout.channels])])
    key, names = select_group(groups, layer=layer, channels=channels, what=str(path))
    prefix = where[key][1]
    full = [f"{prefix}.{base}" if prefix else base for base in names]
    decoded = decode_scanlines(data, layout, tuple(full))
    if decoded is None:
        return None
    return _image([decoded[n] for n in full], names, key, (layout.window[0], layout.window[1]), fields)


#: numpy kind + item size -> OpenEXR pixel type name.
_PIXEL_TYPES = {"f2": "half", "f4": "float", "u4": "uint"}


def _channel_names(c: int) -> tuple[str, ...]:
    return {1: ("Y",), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}.get(c, tuple(f"C{i}" for i in range(c)))


def write_exr(
    path: str | PathLike,
    pixels: np.ndarray,
    *,
    channels: Sequence[str] | None = None,
    attributes: Mapping[str, Any] | None = None,
    half: bool = False,
    compression: str = "ZIP",
) -> None:
    """Write an ``H x W`` or ``H x W x C`` array as a single-part scanline EXR (ZIP-compressed by default).

    Parameters
    ----------
    path
        Output file.
    pixels
        The image; one channel is written as ``Y``, three as ``R,G,B``, four as ``R,G,B,A``.
    channels
        Channel names to use instead (full names, so ``ViewLayer.Combined.R`` works).
    attributes
        Extra header attributes (numbers and strings).
    half
        Write 16-bit half floats instead of 32-bit floats.
    compression
        One of :data:`WRITE_COMPRESSIONS` (all lossless: the pixels read back are the ones written).

    Raises
    ------
    ValueError
        A shape that is not an image, channel names that do not match its channels, or an unknown compression.

    Examples
    --------
    >>> import tempfile, os, numpy as np
    >>> p = os.path.join(tempfile.mkdtemp(), "x.exr")
    >>> write_exr(p, np.ones((2, 3)), attributes={"spp": 4})
    >>> read_exr(p).pixels.shape
    (2, 3, 1)
    >>> write_exr(p, np.ones((2, 3)), compression="RLE")
    >>> read_exr(p).compression
    'RLE'
    """
    import OpenEXR

    if compression not in WRITE_COMPRESSIONS:
        raise ValueError(f"compression must be one of {', '.join(WRITE_COMPRESSIONS)}; got {compression!r}")
    a = np.asarray(pixels)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3:
        raise ValueError(f"pixels must be H x W or H x W x C; got shape {np.shape(pixels)}")
    names = tuple(channels) if channels is not None else _channel_names(a.shape[2])
    if len(names) != a.shape[2]:
        raise ValueError(f"{a.shape[2]} channels but {len(names)} names: {names}")
    dtype = np.float16 if half else np.float32
    chans = {n: np.ascontiguousarray(a[:, :, i], dtype=dtype) for i, n in enumerate(names)}
    header: dict[str, Any] = {"compression": getattr(OpenEXR, f"{compression}_COMPRESSION"), "type": OpenEXR.scanlineimage}
    for k, v in (attributes or {}).items():
        header[k] = float(v) if isinstance(v, (float, np.floating)) else (int(v) if isinstance(v, (int, np.integer)) else str(v))
    with OpenEXR.File(header, chans) as f:
        f.write(str(path))
