"""A flat file of named numpy arrays, read back without copying (memory-mapped).

How chunk results travel from a worker process to the main one, and how the
cache stores them: a worker writes its accumulators once (to the cache
folder, or to a scratch folder in ``/dev/shm``), the main process maps the
file and merges straight from the page cache. Nothing is pickled, nothing is
copied through a pipe (about 17 MB per chunk of 512 x 512 RGB renders).

Layout: the magic ``b"ESEARR1\\n"``, a little-endian uint64 header length, a
JSON header ``{name: [dtype, shape, offset]}``, then each array's raw bytes
(C order) at a 64-byte aligned offset. Only numeric, boolean and unicode
dtypes are stored (no pickle, so a file can never run code). Files are
written to a temporary name and moved into place with :func:`os.replace`.
"""

from __future__ import annotations

import contextlib
import json
import mmap
import os
import tempfile
from collections.abc import Iterator, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["MAGIC", "atomic_file", "write_arrays", "read_arrays"]

#: First bytes of every array file.
MAGIC = b"ESEARR1\n"
_ALIGN = 64


def _aligned(n: int) -> int:
    return (n + _ALIGN - 1) // _ALIGN * _ALIGN


@contextlib.contextmanager
def atomic_file(path: str | PathLike) -> Iterator[Any]:
    """A binary file opened for writing under a temporary name, moved to ``path`` when the block ends.

    A crash (or an exception in the block) never leaves a half-written
    ``path``: the temporary file is removed and ``path`` is untouched.
    """
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_arrays(path: str | PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` to ``path`` atomically; returns the path.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "a.arr")
    >>> _ = write_arrays(p, {"x": np.arange(3.0), "names": np.array(["a", "bc"]), "n": np.asarray(7)})
    >>> d = read_arrays(p); d["x"].tolist(), d["names"].tolist(), d["n"].shape
    ([0.0, 1.0, 2.0], ['a', 'bc'], ())
    """
    p = Path(path)
    items = []
    offset = 0
    for name, a in arrays.items():
        arr = np.asarray(a)
        if not arr.flags.c_contiguous:  # (np.ascontiguousarray would make 0-d arrays 1-d)
            arr = arr.copy(order="C")
        if arr.dtype.kind not in "biufcU":
            raise TypeError(f"array {name!r}: dtype {arr.dtype} cannot be stored (numeric, bool or str only)")
        items.append((name, arr, offset))
        offset = _aligned(offset + arr.nbytes)
    header = {name: [arr.dtype.str, list(arr.shape), off] for name, arr, off in items}
    head = json.dumps(header).encode()
    start = _aligned(len(MAGIC) + 8 + len(head))
    with atomic_file(p) as f:
        f.write(MAGIC + len(head).to_bytes(8, "little") + head)
        for _, arr, off in items:
            f.seek(start + off)
            f.write(memoryview(arr).cast("B") if arr.nbytes else b"")
        f.truncate(start + offset)
    return p


def read_arrays(path: str | PathLike) -> dict[str, np.ndarray]:
    """The arrays of a :func:`write_arrays` file, read-only views of its memory map.

    Raises
    ------
    ValueError
        When the file is not an array file or is truncated.
    OSError
        When it cannot be opened.
    """
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size < len(MAGIC) + 8:
            raise ValueError(f"{path}: not an array file (only {size} bytes)")
        # Map every page at once (one fault per file instead of one per page).
        populate = getattr(mmap, "MAP_POPULATE", 0)
        if populate and hasattr(mmap, "MAP_SHARED"):
            m = mmap.mmap(f.fileno(), 0, flags=mmap.MAP_SHARED | populate, prot=mmap.PROT_READ)
        else:
            m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    if m[: len(MAGIC)] != MAGIC:
        raise ValueError(f"{path}: not an array file (bad magic)")
    n = int.from_bytes(m[len(MAGIC) : len(MAGIC) + 8], "little")
    try:
        header = json.loads(m[len(MAGIC) + 8 : len(MAGIC) + 8 + n])
    except ValueError:
        raise ValueError(f"{path}: damaged header") from None
    start = _aligned(len(MAGIC) + 8 + n)
    out: dict[str, np.ndarray] = {}
    for name, (dtype, shape, off) in header.items():
        dt = np.dtype(dtype)
        if dt.kind not in "biufcU":
            raise ValueError(f"{path}: array {name!r} has a dtype that is not stored ({dt})")
        count = int(np.prod(shape)) if shape else 1
        if count == 0:
            out[name] = np.empty(shape, dtype=dt)
            continue
        if start + off + count * dt.itemsize > size:
            raise ValueError(f"{path}: truncated (array {name!r})")
        out[name] = np.frombuffer(m, dtype=dt, count=count, offset=start + off).reshape(tuple(shape))
    return out
