"""Pool tasks of the analysis: which chunks a task reduces and where its results go.

A task is ``(chunks, fold, crashed[, dests])`` (:func:`run_task`), run with
the pass's :class:`~ese_toolkit.spec.PassSpec`. A pool worker writes each
chunk's result (:func:`~.reduce.to_arrays` form) to its :class:`Dest` — a
scratch file in ``/dev/shm`` (or a cache entry, :mod:`ese_toolkit.cache`) —
and returns a small :class:`Spilled`
instead of pickling 17 MB of accumulators through a pipe; the main process
maps the file (:mod:`ese_toolkit.arrayfile`). Large spec arrays travel the
same way, once per pass (:class:`SharedArray`). A worker given a chunk whose
cache key the main process could not compute hashes its files, keys the
chunk, and maps an existing entry instead of decoding.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ..arrayfile import read_arrays, write_arrays
from ..parallel import in_worker
from ..spec import PassSpec
from .reduce import Chunk
from .stages import pass_kind

__all__ = ["Dest", "Spilled", "Keyed", "SharedArray", "run_task"]


@dataclass(frozen=True)
class Dest:
    """Where a pool task writes one chunk's result (:func:`to_arrays` form, :mod:`ese_toolkit.arrayfile`).

    ``path``: the file; ``None`` with ``cache_dir``: the cache entry of the
    key the worker computes, or (``scratch``) the result kept in memory with
    its key (:class:`Keyed`). ``cache_dir``: the worker keys the chunk,
    hashing the files whose hash ``known`` (per item: image hash, sidecar
    hash, ``None`` when unknown) does not give; an existing entry is mapped
    instead of computed when ``reuse``. ``scratch``: a transport file,
    deleted once merged (in this process, the result stays in memory).
    """

    path: str | None
    scratch: bool = False
    cache_dir: str | None = None
    known: tuple[tuple[str | None, str | None], ...] = ()
    reuse: bool = True


@dataclass(frozen=True)
class Spilled:
    """A chunk result written to ``path``; ``key`` and the file ``hashes`` learned when the worker keyed it.

    ``reused``: the entry existed (the chunk was not computed).
    """

    path: str
    scratch: bool
    key: str | None = None
    hashes: tuple[tuple[str, str], ...] = ()
    reused: bool = False


@dataclass(frozen=True)
class Keyed:
    """A chunk result kept in memory with the cache ``key`` and file ``hashes`` its task computed."""

    result: Any
    key: str
    hashes: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class SharedArray:
    """A large state array written once per pass to ``path``; workers map it instead of unpickling it per task."""

    path: str


@lru_cache(maxsize=4)
def _shared(path: str) -> np.ndarray:
    return read_arrays(path)["a"]


def _identify(chunk: Chunk, dest: Dest, key_opts: Mapping[str, Any]) -> tuple[str, tuple[tuple[str, str], ...]]:
    """The cache key of a chunk, hashing the files whose hashes are not known; and the hashes computed."""
    from ..cache import chunk_key, hash_file
    from ..io.metadata import sidecar_path

    idents, learned = [], []
    for it, (img, side) in zip(chunk.items, dest.known):
        if img is None:
            img = hash_file(it.path)
            learned.append((str(it.path.absolute()), img))
        if side is None:
            sp = sidecar_path(it.path)
            side = hash_file(sp)
            if sp is not None and side != "absent":
                learned.append((str(sp.absolute()), side))
        idents.append([it.name, img, side])
    return chunk_key(key_opts, idents), tuple(learned)


def _one(chunk: Chunk, dest: Dest | None, kind: Any, crashed: Mapping[int, str], key_opts: Any, kwargs: dict[str, Any]) -> Any:
    """One chunk: reduced in memory, or written to its destination (an existing cache entry is reused)."""
    local = dest is not None and dest.scratch and not in_worker()
    if dest is None or (local and dest.cache_dir is None):
        return kind.reduce(chunk, crashed=crashed, **kwargs)
    key, learned, path = None, (), dest.path
    if dest.cache_dir is not None:
        key, learned = _identify(chunk, dest, key_opts)
        entry = os.path.join(dest.cache_dir, "chunks", f"{key}.arr")
        try:
            if dest.reuse and kind.from_arrays(read_arrays(entry), chunk) is not None:
                return Spilled(entry, False, key, learned, reused=True)
        except (OSError, ValueError):
            pass
        if path is None and not dest.scratch:
            path = entry
    r = kind.reduce(chunk, crashed=crashed, **kwargs)
    if path is None or local:
        return r if key is None else Keyed(r, key, learned)
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        write_arrays(path, kind.to_arrays(r, chunk))
    except OSError:  # a full /dev/shm or disk: send the result itself
        return r if key is None else Keyed(r, key, learned)
    return Spilled(path, dest.scratch, key, learned)


def _mapped(value: Any) -> Any:
    return _shared(value.path) if isinstance(value, SharedArray) else value


def run_task(task: tuple[Any, ...], *, spec: PassSpec, key_opts: Any = None) -> Any:
    """One task: several chunks, reduced one by one; folded into one result when asked.

    ``task`` is ``(chunks, fold, crashed[, dests])``; ``crashed`` maps the
    index of an item that killed a worker twice to its skip reason;
    ``dests`` gives each chunk's :class:`Dest`: the result is written there
    and a :class:`Spilled` returned instead (the main process maps the file:
    nothing large goes through the pipe). ``spec``: the pass
    (:class:`~ese_toolkit.spec.PassSpec`, its large arrays as
    :class:`SharedArray`); ``key_opts``: the options of the cache key
    (:func:`ese_toolkit.cache.chunk_key`), for chunks the worker keys.
    """
    chunks, folded, crashed, *rest = task
    dests = rest[0] if rest and rest[0] is not None else (None,) * len(chunks)
    kind, kwargs = pass_kind(spec.stage), spec.resolve(_mapped).kwargs()
    if folded:
        return kind.fold([kind.reduce(c, crashed=crashed, **kwargs) for c in chunks])
    return [_one(c, d, kind, crashed, key_opts, kwargs) for c, d in zip(chunks, dests)]
