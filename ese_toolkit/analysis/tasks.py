"""Pool tasks of the analysis: which chunks a task reduces and where its results go.

A task is ``(chunks, fold, crashed[, dests])`` (:func:`run_task`). A pool
worker writes each chunk's result (:func:`~.reduce.to_arrays` form) to its
:class:`Dest` — the chunk's cache entry, or a scratch file in ``/dev/shm`` —
and returns a small :class:`Spilled` instead of pickling 17 MB of
accumulators through a pipe; the main process maps the file
(:mod:`ese_toolkit.arrayfile`). Large state arrays travel the same way, once
per pass (:class:`SharedArray`). A worker given a chunk whose cache key the
main process could not compute hashes its files, keys the chunk, and maps
an existing entry instead of decoding (:mod:`ese_toolkit.cache`).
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
from .reduce import Chunk
from .stages import pass_kind

__all__ = ["Dest", "Spilled", "SharedArray", "run_task"]


@dataclass(frozen=True)
class Dest:
    """Where a pool task writes one chunk's result (:func:`to_arrays` form, :mod:`ese_toolkit.arrayfile`).

    ``path``: the file; ``None`` for a cache entry whose key the worker
    computes (``cache_dir``), hashing the files whose hash ``known`` (per
    item: image hash, sidecar hash, ``None`` when unknown) does not give;
    an existing entry is mapped instead of computed when ``reuse``.
    ``scratch``: a transport file, deleted once merged.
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


def _one(chunk: Chunk, dest: Dest | None, stage: str, crashed: Mapping[int, str], key_opts: Any, state: dict[str, Any]) -> Any:
    """One chunk: reduced in memory, or written to its destination (an existing cache entry is reused)."""
    kind = pass_kind(stage)
    if dest is None or (dest.scratch and not in_worker()):
        return kind.reduce(chunk, crashed=crashed, **state)
    key, learned, path = None, (), dest.path
    if path is None:
        key, learned = _identify(chunk, dest, key_opts)
        path = os.path.join(dest.cache_dir, "chunks", f"{key}.arr")
        try:
            if not dest.reuse:
                raise OSError("fresh")
            if kind.from_arrays(read_arrays(path), chunk) is not None:
                return Spilled(path, False, key, learned, reused=True)
        except (OSError, ValueError):
            pass
    r = kind.reduce(chunk, crashed=crashed, **state)
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        write_arrays(path, kind.to_arrays(r, chunk))
    except OSError:  # a full /dev/shm or disk: send the result itself
        return r
    return Spilled(path, dest.scratch, key, learned)


def run_task(task: tuple[Any, ...], *, stage: str, key_opts: Any = None, **state: Any) -> Any:
    """One task: several chunks, reduced one by one; folded into one result when asked.

    ``task`` is ``(chunks, fold, crashed[, dests])``; ``crashed`` maps the
    index of an item that killed a worker twice to its skip reason;
    ``dests`` gives each chunk's :class:`Dest`: the result is written there
    and a :class:`Spilled` returned instead (the main process maps the file:
    nothing large goes through the pipe). ``key_opts``: the options of the
    cache key (:func:`ese_toolkit.cache.chunk_key`), for chunks the worker keys.
    """
    chunks, folded, crashed, *rest = task
    dests = rest[0] if rest and rest[0] is not None else (None,) * len(chunks)
    state = {k: (_shared(v.path) if isinstance(v, SharedArray) else v) for k, v in state.items()}
    if folded:
        kind = pass_kind(stage)
        return kind.fold([kind.reduce(c, crashed=crashed, **state) for c in chunks])
    return [_one(c, d, stage, crashed, key_opts, state) for c, d in zip(chunks, dests)]
