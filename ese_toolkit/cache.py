"""Persisting a pass's state so an interrupted or extended analysis resumes.

:func:`ese_toolkit.analysis.analyze` (and every pass of the stream) cuts the
renders into content-defined chunks (:func:`ese_toolkit.chunks.chunk_bounds`);
a chunk's result — its per-render rows and its mergeable float64
accumulators — is keyed by the hash of the options that shape it (the
pass's keyed :class:`~ese_toolkit.spec.PassSpec` fields: the reference's
identity, convention, colour, relative form, layer, channels, image shape,
the pass) and of the identities of the chunk's files. The cache is written
at checkpoints, not per chunk (:mod:`ese_toolkit.analysis.runner`):

- every :data:`~ese_toolkit.analysis.runner.CHECKPOINT_S` seconds, and
  after the last whole group before the last chunk, the groups of chunks
  merged so far (in their fixed order) are stored as one *prefix* entry per
  pass, with the keys of the chunks it merges; when the pass ends, its
  merged result is stored as the prefix of all its chunks. No chunk has an
  entry of its own. So the cache holds a few sets of accumulators per pass
  whatever the number of renders, and a run writes two of them (at 512 x
  512, 120 renders: 36 MB instead of the 303 MB one entry per chunk wrote;
  at 1920 x 1080, 32 renders, 141 MB instead of 423 MB);
- a rerun maps the pass's result; a killed run loses what was merged since
  its last checkpoint;
- renders added to the folder later are folded in: appending after the last
  name reuses the prefix of the whole groups before the last chunk, and
  computes the chunks after it; a file inserted or changed inside a prefix
  invalidates it (its merged accumulators cannot be split): the run resumes
  from the longest older prefix before it (up to :data:`OLDER_PREFIXES`
  are kept, :func:`thin_prefixes`), and the renders after it are computed
  again (the product decision of issue 18: a grown render set costs only its
  growth, a changed one about the second half from the change on);
- a changed file or option gives a new key, so a stale result is never used;
- merging cached and fresh chunk results in chunk order gives exactly the
  bits of a run without the cache.

A file's identity is its name and the xxh3-128 hash of its bytes (and of
its metadata sidecar's). The hash is computed by the pool worker that decodes
the file, from the bytes it reads anyway (the decoder then reads them from
the page cache), and remembered in ``index.json`` against the file's size,
``mtime_ns``, ``ctime_ns`` and inode, as git's index does: a rerun finds
its keys from the index without reading any file, and a file is hashed again
only when one of them changed. A file modified within :data:`RACY_S`
seconds of the run is not remembered (git's "racily clean" rule: a rewrite
within one timestamp tick could keep the signature). A worker given a chunk
whose key the index could not tell hashes its files first and, when the
entry exists (a touched but unchanged file), maps it instead of decoding.

Entries are flat array files (:mod:`ese_toolkit.arrayfile`) that pool
workers write themselves and the main process maps without copying; every
file is written to a temporary name and moved into place with
:func:`os.replace`, so a crash never leaves a half-written entry. No pickle.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .arrayfile import atomic_file, read_arrays, write_arrays

__all__ = ["FORMAT", "RACY_S", "OLDER_PREFIXES", "thin_prefixes", "ChunkCache", "hash_file", "stat_signature", "known_hashes", "chunk_key", "atomic_write_bytes"]

#: Bumped whenever what a cache entry holds changes.
FORMAT = 4
#: Files modified less than this many seconds before the run are not cached.
RACY_S = 2.0
#: Older prefixes kept beside the latest and the longest older one (one per power of two below its length: about 1/2, 1/4, 1/8 of it).
OLDER_PREFIXES = 3


def thin_prefixes(lengths: Sequence[int], latest: int, *, keep: int | None = None) -> list[int]:
    """Which older prefix lengths to keep beside the latest one: the longest, and the longest at most ``2**j`` for the ``keep`` largest ``2**j < latest``.

    The longest is where renders appended after the latest resume (a pass's
    result is the latest prefix, the last whole group before it the
    longest older one). Each level's holder only changes while the latest
    is below it, so thinning after every checkpoint keeps what a later one
    needs, and a file changed at chunk ``c`` (beyond the lowest level) costs
    at most about the chunks from ``c / 2`` on.

    Examples
    --------
    >>> thin_prefixes([4, 8, 12, 16, 20, 24, 28], 32)
    [28, 16, 8, 4]
    >>> thin_prefixes([4, 12], 16)
    [12, 4]
    """
    keep = OLDER_PREFIXES if keep is None else keep
    out: list[int] = [max(lengths)] if len(lengths) else []
    level = 1 << max(int(latest) - 1, 1).bit_length() - 1  # the largest power of two below latest
    while level >= 1 and len(out) < keep + 1:
        best = max((m for m in lengths if m <= level), default=None)
        if best is not None and best not in out:
            out.append(best)
        level //= 2
    return out


def atomic_write_bytes(path: str | PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and :func:`os.replace` (:func:`~ese_toolkit.arrayfile.atomic_file`)."""
    with atomic_file(path) as f:
        f.write(data)


def hash_file(path: str | PathLike | None) -> str:
    """xxh3-128 hex digest of a file's bytes; ``"absent"`` when it does not exist (or ``path`` is ``None``).

    Examples
    --------
    >>> hash_file("/no/such/file")
    'absent'
    """
    if path is None:
        return "absent"
    try:
        import xxhash

        h = xxhash.xxh3_128()
    except ImportError:  # pragma: no cover - xxhash is a dependency
        h = hashlib.sha1(usedforsecurity=False)
    try:
        with open(path, "rb") as f:
            if os.fstat(f.fileno()).st_size:
                with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:  # hashed from the page cache, no copy
                    h.update(m)
    except (OSError, ValueError):
        return "absent"
    return h.hexdigest()


def stat_signature(path: str | PathLike | None, *, now: float | None = None) -> list[int] | None:
    """``[size, mtime_ns, ctime_ns, inode]``, or ``None`` when missing or modified within :data:`RACY_S` s of ``now``."""
    if path is None:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    t = time.time() if now is None else now
    if max(st.st_mtime_ns, st.st_ctime_ns) > (t - RACY_S) * 1e9:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


def known_hashes(paths: Sequence[str | PathLike | None], index: Mapping[str, Any], *, now: float | None = None) -> list[str | None]:
    """The content hash of each path that ``index`` remembers with its current stat signature, else ``None``.

    A missing file (or ``None``) is ``"absent"`` (known without reading).
    """
    out: list[str | None] = []
    for p in paths:
        if p is None or not os.path.exists(p):
            out.append("absent")
            continue
        sig = stat_signature(p, now=now)
        e = index.get(str(Path(p).absolute()))
        out.append(e[4] if sig is not None and e is not None and list(e[:4]) == sig else None)
    return out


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

    def _ensure(self) -> None:
        (self.folder / "chunks").mkdir(parents=True, exist_ok=True)

    def path_for(self, key: str) -> Path:
        """Where the entry of ``key`` lives (the folder is created; workers write there)."""
        self._ensure()
        return self._path(key)

    def _path(self, key: str) -> Path:
        return self.folder / "chunks" / f"{key}.arr"

    def holds_entries(self) -> bool:
        """Whether anything could be reused (an entry or a prefix is stored, and not ``fresh``)."""
        if self.fresh:
            return False
        chunks = self.folder / "chunks"
        return any(self.folder.glob("prefix-*.arr")) or (chunks.is_dir() and any(chunks.glob("*.arr")))

    def has(self, key: str) -> bool:
        return not self.fresh and self._path(key).is_file()

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The arrays stored under ``key`` (memory-mapped, read-only), or ``None`` (missing or damaged)."""
        if self.fresh:
            return None
        try:
            data = read_arrays(self._path(key))
        except (OSError, ValueError):  # truncated, not an array file: recompute it
            return None
        self.used.add(key)
        return data

    def save(self, key: str, arrays: Mapping[str, np.ndarray]) -> None:
        """Store ``arrays`` under ``key`` atomically."""
        write_arrays(self.path_for(key), arrays)
        self.used.add(key)

    def read_index(self) -> dict[str, Any]:
        """``abs path -> [size, mtime_ns, ctime_ns, inode, hash]`` as last written (``{}`` if none)."""
        if self.fresh:
            return {}
        try:
            d = json.loads((self.folder / "index.json").read_text())
        except (OSError, ValueError):
            return {}
        return d.get("files", {}) if isinstance(d, dict) and d.get("format") == FORMAT else {}

    def write_index(self, files: Mapping[str, Any]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.folder / "index.json", (json.dumps({"format": FORMAT, "files": files}) + "\n").encode())

    def _prefix_path(self, stage: str, m: int | None = None) -> Path:
        """The latest prefix of ``stage`` (``m=None``), or the older one that merges ``m`` chunks."""
        return self.folder / (f"prefix-{stage}.arr" if m is None else f"prefix-{stage}.{m}.arr")

    def _read_prefix(self, path: Path) -> tuple[list[str], dict[str, np.ndarray]] | None:
        try:
            data = dict(read_arrays(path))
            keys = [str(k) for k in np.asarray(data.pop("prefix_keys")).reshape(-1)]
        except (OSError, ValueError, KeyError):  # missing or damaged
            return None
        return keys, data

    def _older_prefixes(self, stage: str) -> dict[int, Path]:
        out = {}
        for p in self.folder.glob(f"prefix-{stage}.*.arr"):
            m = p.name[len(f"prefix-{stage}.") : -len(".arr")]
            if m.isdigit():
                out[int(m)] = p
        return out

    def load_prefixes(self, stage: str) -> Iterator[tuple[list[str], dict[str, np.ndarray]]]:
        """The stored prefixes of ``stage``, longest first: the keys of the chunks each merges, and its arrays.

        A damaged one is left out (the caller then starts from a shorter one, or the chunk files).
        """
        if self.fresh:
            return
        older = self._older_prefixes(stage)
        for path in [self._prefix_path(stage), *(older[m] for m in sorted(older, reverse=True))]:
            got = self._read_prefix(path)
            if got is not None:
                yield got

    def save_prefix(self, stage: str, keys: Sequence[str], arrays: Mapping[str, np.ndarray]) -> None:
        """Store the merged result of the chunks ``keys`` (in order), then drop their chunk files.

        This compaction keeps the cache at one merged set of accumulators plus
        the few chunks not yet folded in, whatever the number of renders. The
        previous prefix is kept (renamed, not rewritten) when it is a prefix of
        this one; of those older prefixes, at most :data:`OLDER_PREFIXES`
        survive, one per power of two below this one's length
        (:func:`thin_prefixes`), so a file changed inside the latest one costs
        about the chunks from half its position on, not all of them.
        """
        self._ensure()
        keys = list(keys)
        latest = self._prefix_path(stage)
        prev = None if self.fresh else self._read_prefix(latest)
        older = self._older_prefixes(stage)
        if prev is not None and len(prev[0]) < len(keys) and prev[0] == keys[: len(prev[0])]:
            older[len(prev[0])] = self._prefix_path(stage, len(prev[0]))
            os.replace(latest, older[len(prev[0])])
        keep = set(thin_prefixes(sorted(older), len(keys)))
        for m, path in older.items():
            got = self._read_prefix(path) if m in keep else None
            if got is None or got[0] != keys[:m]:
                path.unlink(missing_ok=True)
        write_arrays(latest, {"prefix_keys": np.asarray(keys, dtype=str), **arrays})
        for k in keys:
            self.used.discard(k)
            try:
                self._path(k).unlink()
            except OSError:
                pass

    def prune(self) -> int:
        """Delete the entries this run did not use; returns how many."""
        gone = 0
        if not (self.folder / "chunks").is_dir():
            return 0
        for p in [*(self.folder / "chunks").glob("*.arr"), *(self.folder / "chunks").glob("*.npz")]:
            if p.suffix != ".arr" or p.stem not in self.used:
                try:
                    p.unlink()
                    gone += 1
                except OSError:
                    pass
        for p in self.folder.glob("prefix-*.npz"):  # left by format 2
            if p.is_file():
                p.unlink()
        for p in (self.folder / "chunks").glob(".*.tmp"):  # left by a killed run
            try:
                p.unlink()
            except OSError:
                pass
        return gone
