"""The fast path of :func:`~ese_toolkit.io.read_exr` for the EXR files renderers write most.

A single-part scanline file with ``ZIP`` compression and full-resolution
``HALF``, ``FLOAT`` or ``UINT`` channels (Blender's and OpenImageIO's
default, and what ``write_exr`` writes) is decoded here: the
chunk table is walked in Python, each chunk is inflated by libdeflate (the
inflater OpenEXR 3.x itself links; the ``deflate`` package), and OpenEXR's
ZIP predictor and byte interleave are undone in C (``_exr.c``). Only the
chosen channels are cut out of the lines. That is 7-10 % less CPU per
512 x 512 RGB float render than ``OpenEXR.File``, and about 20 % less for
a Blender multilayer file, whose other layers are never copied
(``benchmarks/bench_read.py``, ``docs/benchmarks.md``). ``NO`` and ``ZIPS``
(one scanline per chunk) are left to OpenEXR: a chunk loop in Python costs
more there than it saves.

The path is strict: anything else (tiles, several parts, deep data, another
compression, subsampled channels) or anything inconsistent (a short or
out-of-range chunk table, a chunk that names the wrong line or has the wrong
size, a failed inflate) gives ``None``, and OpenEXR reads the file, so its
reasons for a broken file and its recovery of damaged tables are kept. The
decoded bytes are OpenEXR's bit for bit (``tests/io/test_exr_scanline.py``
checks every supported variant against ``OpenEXR.File``).

References
----------
OpenEXR file layout, https://openexr.com/en/latest/OpenEXRFileLayout.html;
the ZIP compressor, ``src/lib/OpenEXR/ImfZip.cpp`` of OpenEXR 3.x.
"""

from __future__ import annotations

import os
import struct
import threading
from dataclasses import dataclass
from os import PathLike

import numpy as np

try:
    from . import _exr
except ImportError:  # pragma: no cover - built with the package
    _exr = None

__all__ = ["ScanlineLayout", "scanline_layout", "read_scanline_file", "decode_scanlines", "unzip_reorder", "COMPRESSIONS", "HEADER_PROBE", "KEEP_BYTES"]

#: Compression code -> (name, scanlines per chunk) that the fast path decodes.
COMPRESSIONS: dict[int, tuple[str, int]] = {3: ("ZIP", 16)}

#: OpenEXR pixel type code -> little-endian numpy dtype.
_DTYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_LONG_NAMES = 0x400  # the only version flag the fast path accepts (tiles, deep data, parts: OpenEXR)


@dataclass(frozen=True)
class ScanlineLayout:
    """What the fast path needs of a file's header.

    ``channels``: ``(name, dtype)`` in file order (OpenEXR sorts them by
    name); ``window``: ``(xmin, ymin, xmax, ymax)``; ``table``: the byte
    offset of the chunk table.
    """

    channels: tuple[tuple[str, np.dtype], ...]
    compression: int
    window: tuple[int, int, int, int]
    table: int

    @property
    def width(self) -> int:
        return self.window[2] - self.window[0] + 1

    @property
    def height(self) -> int:
        return self.window[3] - self.window[1] + 1


def _cstring(data: bytes, at: int, limit: int) -> tuple[str, int]:
    end = data.index(b"\0", at, at + limit + 1)
    return data[at:end].decode("utf-8"), end + 1  # (UnicodeDecodeError is a ValueError: the callers fall back)


def _chlist(value: bytes) -> list[tuple[str, int, int, int]] | None:
    """``(name, pixel type, x sampling, y sampling)`` of a ``chlist`` value."""
    out, at = [], 0
    while at < len(value) and value[at] != 0:
        name, at = _cstring(value, at, 255)
        if at + 16 > len(value):
            return None
        ptype, _, xs, ys = struct.unpack_from("<iB3xii", value, at)
        out.append((name, ptype, xs, ys))
        at += 16
    return out


def scanline_layout(data: bytes) -> ScanlineLayout | None:
    """The layout of a file the fast path decodes, from its bytes; ``None`` for any other file."""
    if len(data) < 8 or data[:4] != b"\x76\x2f\x31\x01" or data[4] != 2 or (int.from_bytes(data[5:8], "little") << 8) & ~_LONG_NAMES:
        return None
    attrs: dict[str, tuple[str, bytes]] = {}
    at = 8
    try:
        while data[at] != 0:
            name, at = _cstring(data, at, 255)
            kind, at = _cstring(data, at, 255)
            (size,) = struct.unpack_from("<i", data, at)
            if size < 0 or at + 4 + size > len(data):
                return None
            attrs[name] = (kind, data[at + 4 : at + 4 + size])
            at += 4 + size
    except (ValueError, IndexError, struct.error):
        return None
    return _layout(attrs, at + 1)


def _layout(attrs: dict[str, tuple[str, bytes]], table: int) -> ScanlineLayout | None:
    try:
        chans = _chlist(attrs["channels"][1]) if attrs["channels"][0] == "chlist" else None
        comp = attrs["compression"][1][0]
        window = struct.unpack("<4i", attrs["dataWindow"][1])
    except (KeyError, IndexError, ValueError, struct.error):
        return None
    if not chans or comp not in COMPRESSIONS or window[2] < window[0] or window[3] < window[1]:
        return None
    if any(xs != 1 or ys != 1 or t not in _DTYPES for _, t, xs, ys in chans):
        return None
    return ScanlineLayout(tuple((n, _DTYPES[t]) for n, t, _, _ in chans), comp, window, table)


def unzip_reorder(src: bytes | memoryview, dst: np.ndarray) -> None:
    """Undo OpenEXR's ZIP predictor and byte interleave of one inflated chunk into ``dst`` (uint8, same length).

    Examples
    --------
    >>> out = np.empty(4, np.uint8)
    >>> unzip_reorder(bytes([1, 129, 130, 128]), out); out.tolist()  # stored: deltas of [1, 2, 4, 4], halves [1, 2] [4, 4]
    [1, 4, 2, 4]
    """
    if _exr is not None:
        _exr.unzip_reorder(dst, src)
        return
    s = np.frombuffer(src, dtype=np.uint8)
    t = ((np.cumsum(s.astype(np.int64) - 128) + 128) & 0xFF).astype(np.uint8)  # t[i] = t[i-1] + s[i] - 128
    half = (s.size + 1) // 2
    dst[0::2] = t[:half]
    dst[1::2] = t[half:]


def decode_scanlines(data: bytes | memoryview, layout: ScanlineLayout, names: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The full channels ``names`` of a fast-path file as ``H x W`` arrays of their stored dtype; ``None`` if inconsistent.

    Each chunk is inflated, reordered into a small scratch buffer (it stays
    in cache) and its lines' runs of the chosen channels copied into their
    planes, in one C call per chunk (``_exr.scatter_lines``).
    """
    w, h = layout.width, layout.height
    line = sum(dt.itemsize for _, dt in layout.channels) * w
    per = COMPRESSIONS[layout.compression][1]
    count = (h + per - 1) // per
    if layout.table + 8 * count > len(data):
        return None
    out: dict[str, np.ndarray] = {}
    runs, col = [], 0
    for name, dt in layout.channels:
        if name in names:
            out[name] = np.empty((h, w), dtype=dt)
            runs.append((out[name], col, w * dt.itemsize))
        col += w * dt.itemsize
    return out if _fill(runs, data, layout, line, per, count) else None


def _fill(runs: list[tuple[np.ndarray, int, int]], data: bytes | memoryview, layout: ScanlineLayout, line: int, per: int, count: int) -> bool:
    """Every chunk's runs into their planes (``runs``: plane, byte offset in the line, bytes); ``False`` at the first inconsistency."""
    import deflate

    h, ymin, mv = layout.height, layout.window[1], memoryview(data)
    scratch = _scratch(per * line)
    planes, cols = tuple(r[0] for r in runs), tuple((r[1], r[2]) for r in runs)
    for i, off in enumerate(np.frombuffer(data, dtype="<u8", count=count, offset=layout.table).tolist()):
        want = min(per, h - i * per) * line
        if off + 8 > len(data):
            return False
        y, size = struct.unpack_from("<ii", data, off)
        if y != ymin + i * per or size <= 0 or off + 8 + size > len(data) or size > want:
            return False
        chunk = mv[off + 8 : off + 8 + size]
        if size == want:  # stored as it is (OpenEXR does when compressing does not help)
            src, reorder = chunk, False
        else:
            try:
                src, reorder = deflate.zlib_decompress(chunk, want), True
            except deflate.DeflateError:
                return False
            if len(src) != want:
                return False
        if _exr is not None:
            _exr.scatter_lines(src, scratch, planes, cols, i * per, line, reorder)
        else:
            _scatter_numpy(src, scratch, runs, i * per, line, reorder)
    return True


def _scatter_numpy(src: bytes | memoryview, scratch: np.ndarray, runs: list[tuple[np.ndarray, int, int]], row0: int, line: int, reorder: bool) -> None:
    """``_exr.scatter_lines`` in numpy (when the C kernel is not built)."""
    n = len(src)
    rows = scratch[:n] if reorder else np.frombuffer(src, dtype=np.uint8)
    if reorder:
        unzip_reorder(src, rows)
    rows = rows.reshape(n // line, line)
    for plane, col, nbytes in runs:
        plane.view(np.uint8).reshape(plane.shape[0], nbytes)[row0 : row0 + rows.shape[0]] = rows[:, col : col + nbytes]


_LOCAL = threading.local()


#: Largest buffer kept per thread between files (bigger files get a buffer of their own, freed after).
KEEP_BYTES = 64 << 20


def _scratch(n: int, name: str = "lines") -> np.ndarray:
    """A per-thread byte buffer of at least ``n`` bytes, reused across files (no page faults per file)."""
    buf = getattr(_LOCAL, name, None)
    if buf is not None and buf.size >= n:
        return buf
    buf = np.empty(max(n, 1), dtype=np.uint8)
    if n <= KEEP_BYTES:
        setattr(_LOCAL, name, buf)
    return buf


#: Bytes read first to find a fast-path layout (headers are a few hundred bytes; Blender's multilayer ones a few KB).
HEADER_PROBE = 1 << 16


def read_scanline_file(path: str | PathLike) -> tuple[memoryview, ScanlineLayout] | None:
    """The bytes and layout of a file the fast path decodes; ``None`` for any other file.

    The bytes are a view of a per-thread buffer, valid until the thread's
    next call. Only the first :data:`HEADER_PROBE` bytes are read of a file
    that is not for the fast path. Raises ``OSError`` as ``open`` does.
    """
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        mv = memoryview(_scratch(size, "file"))[:size]
        got = f.readinto(mv[: min(size, HEADER_PROBE)])
        layout = scanline_layout(bytes(mv[:got]))
        if layout is None:
            return None
        while got < size:
            k = f.readinto(mv[got:])
            if not k:
                return None  # shorter than its size (truncated meanwhile)
            got += k
    return mv, layout
