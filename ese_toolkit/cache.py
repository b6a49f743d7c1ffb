"""Persisting chunk results so an interrupted or extended analysis resumes.

:func:`ese_toolkit.analysis.analyze` cuts the renders into content-defined
chunks (:func:`ese_toolkit.parallel.chunk_bounds`) and stores each chunk's
result — its per-render rows and its mergeable float64 accumulators — in one
file named by a key: the hash of the options that shape the result (the
reference's identity, convention, colour, relative form, layer, channels,
image shape, the pass) and of the identities of the chunk's files (name,
content hash of the image and of its sidecar). So

- a killed run loses at most the chunks that were in flight;
- the cache stays small: every few seconds the chunks merged so far (in
  their fixed order) are compacted into one *prefix* entry per pass and their
  chunk files deleted, so it holds one set of accumulators plus a handful of
  chunks, not one set per chunk;
- renders added to the folder later are folded in: appending after the last
  name reuses the prefix and recomputes only the chunks after it; a file
  inserted or changed inside the prefix invalidates the prefix (its merged
  accumulators cannot be split), and those renders are computed again;
- a changed file or option gives a new key, so a stale result is never used;
- merging cached and fresh chunk results in chunk order gives exactly the
  bits of a run without the cache.

Content hashes are remembered in ``index.json`` against each file's size,
``mtime_ns``, ``ctime_ns`` and inode, as git's index does: a file is hashed
again only when one of them changed (``verify=True`` re-hashes everything).
Every file is written to a temporary name and moved into place with
:func:`os.replace`, so a crash never leaves a half-written entry. Cache files
are plain ``.npz`` archives read without pickle.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FORMAT", "ChunkCache", "file_hashes", "chunk_key", "atomic_write_bytes"]

#: Bumped whenever what a cache entry holds changes.
FORMAT = 2
_BLOCK = 1 << 20


def atomic_write_bytes(path: str | PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and :func:`os.replace`."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _hasher() -> Any:
    """xxh3-128 (memory speed) when ``xxhash`` is installed, else SHA-1."""
    try:
        import xxhash
    except ImportError:  # pragma: no cover - xxhash is a dependency
        return hashlib.sha1(usedforsecurity=False)
    return xxhash.xxh3_128()


def _hash_file(path: Path) -> str:
    h = _hasher()
    try:
        with open(path, "rb") as f:
            while block := f.read(_BLOCK):
                h.update(block)
    except OSError:
        return "missing"
    return h.hexdigest()


def _stat_sig(path: Path) -> list[int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


def file_hashes(paths: Sequence[Path], *, index: dict[str, Any] | None = None, threads: int | None = None) -> tuple[list[str], dict[str, Any]]:
    """Content hashes of ``paths`` (xxh3-128), reusing ``index`` entries whose stat still matches.

    Returns the hashes and the updated index (``abs path -> [size, mtime_ns,
    ctime_ns, inode, hash]``). A missing file hashes to ``"missing"``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.bin"
    >>> _ = p.write_bytes(b"abc")
    >>> h, idx = file_hashes([p])
    >>> h == file_hashes([p], index=idx)[0] == ["06b05ab6733a618578af5f94892f3950"]
    True
    """
    index = dict(index or {})
    keys = [str(Path(p).absolute()) for p in paths]
    sigs = [_stat_sig(Path(p)) for p in paths]
    out: list[str | None] = [None] * len(paths)
    todo = []
    for i, (k, s) in enumerate(zip(keys, sigs)):
        e = index.get(k)
        if s is not None and e is not None and list(e[:4]) == s:
            out[i] = e[4]
        else:
            todo.append(i)
    if todo:
        with ThreadPoolExecutor(max_workers=threads or min(8, os.cpu_count() or 1)) as ex:
            for i, h in zip(todo, ex.map(lambda j: _hash_file(Path(paths[j])), todo)):
                out[i] = h
                if sigs[i] is not None and h != "missing":
                    index[keys[i]] = [*sigs[i], h]
    return [str(h) for h in out], index


def chunk_key(options: Mapping[str, Any], identities: Iterable[Any]) -> str:
    """The cache key of one chunk: SHA-256 of the options and the files' identities."""
    blob = json.dumps({"format": FORMAT, "options": options, "files": list(identities)}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


class ChunkCache:
    """A folder of chunk results keyed by :func:`chunk_key`.

    Parameters
    ----------
    folder
        Created when missing. ``ese analyze`` uses ``OUT/.ese-cache``.
    fresh
        Ignore existing entries (they are overwritten as chunks are computed).
    """

    def __init__(self, folder: str | PathLike, *, fresh: bool = False) -> None:
        self.folder = Path(folder)
        self.fresh = bool(fresh)
        self.used: set[str] = set()
        #: Content hashes to write with the first entry (see :meth:`remember`).
        self.pending_index: dict[str, Any] | None = None

    def _ensure(self) -> None:
        (self.folder / "chunks").mkdir(parents=True, exist_ok=True)
        if self.pending_index is not None:
            files, self.pending_index = self.pending_index, None
            self.write_index(files)

    def remember(self, files: Mapping[str, Any]) -> None:
        """Keep the file index; it is written with the first entry (or by :meth:`flush`)."""
        self.pending_index = dict(files)

    def flush(self) -> None:
        """Write what is pending, if the cache folder exists or something was stored."""
        if self.pending_index is not None and self.folder.is_dir():
            self._ensure()

    def _path(self, key: str) -> Path:
        return self.folder / "chunks" / f"{key}.npz"

    def has(self, key: str) -> bool:
        return not self.fresh and self._path(key).is_file()

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The arrays stored under ``key``, or ``None`` (missing or damaged)."""
        if self.fresh:
            return None
        try:
            with np.load(self._path(key), allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception:  # truncated, not a zip, a bad member: recompute it
            return None
        self.used.add(key)
        return data

    def save(self, key: str, arrays: Mapping[str, np.ndarray]) -> None:
        """Store ``arrays`` under ``key`` atomically."""
        import io

        buf = io.BytesIO()
        np.savez(buf, **arrays)
        self._ensure()
        atomic_write_bytes(self._path(key), buf.getvalue())
        self.used.add(key)

    def _prefix_path(self, stage: str) -> Path:
        return self.folder / f"prefix-{stage}.npz"

    def load_prefix(self, stage: str) -> tuple[list[str], dict[str, np.ndarray]] | None:
        """The stored prefix of ``stage``: the keys of the chunks it merges, and its arrays."""
        if self.fresh:
            return None
        try:
            with np.load(self._prefix_path(stage), allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            keys = [str(k) for k in data.pop("prefix_keys")]
        except Exception:  # missing or damaged: start from the chunk files
            return None
        return keys, data

    def save_prefix(self, stage: str, keys: Sequence[str], arrays: Mapping[str, np.ndarray]) -> None:
        """Store the merged result of the chunks ``keys`` (in order), then drop their chunk files.

        This compaction keeps the cache at one merged set of accumulators plus
        the few chunks not yet folded in, whatever the number of renders.
        """
        import io

        buf = io.BytesIO()
        np.savez(buf, prefix_keys=np.asarray(list(keys), dtype=str), **arrays)
        self._ensure()
        atomic_write_bytes(self._prefix_path(stage), buf.getvalue())
        for k in keys:
            self.used.discard(k)
            try:
                self._path(k).unlink()
            except OSError:
                pass

    def read_index(self) -> dict[str, Any]:
        if self.fresh:
            return {}
        try:
            d = json.loads((self.folder / "index.json").read_text())
        except (OSError, ValueError):
            return {}
        return d.get("files", {}) if isinstance(d, dict) and d.get("format") == FORMAT else {}

    def write_index(self, files: Mapping[str, Any]) -> None:
        (self.folder).mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.folder / "index.json", (json.dumps({"format": FORMAT, "files": files}) + "\n").encode())

    def prune(self) -> int:
        """Delete the entries this run did not use; returns how many."""
        gone = 0
        if not (self.folder / "chunks").is_dir():
            return 0
        for p in (self.folder / "chunks").glob("*.npz"):
            if p.stem not in self.used:
                try:
                    p.unlink()
                    gone += 1
                except OSError:
                    pass
        for p in (self.folder / "chunks").glob(".*.tmp"):  # left by a killed run
            try:
                p.unlink()
            except OSError:
                pass
        return gone
