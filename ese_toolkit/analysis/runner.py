"""The pass runner: every chunk of one pass, from the cache or a backend, merged in a fixed order.

The merge tree depends only on the chunks: chunk results fold into groups of
:data:`GROUP` consecutive chunks, groups fold into the total, always in
order. A Dask task reduces one group (or a run of uncached chunks of it) with
the same code, so every backend (this process, local workers, Dask) gives
the same bits.

The cache (:mod:`ese_toolkit.cache`) is written at checkpoints, not per
chunk: every :data:`CHECKPOINT_S` seconds and after the last whole group
that does not hold the last chunk, the groups merged so far are stored as
one prefix entry (a few shorter ones are kept,
:func:`~ese_toolkit.cache.thin_prefixes`); when the pass ends, its merged
result is stored as the prefix of every chunk. A rerun maps that one entry;
renders appended later (they change the last chunk) resume from the last
whole group; a killed run resumes from its last checkpoint; a changed file
from the longest prefix before it. See ``docs/scale.md``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._progress import progress_callback
from ..parallel import release_background_imports
from ..spec import PassSpec, pass_spec
from .read import Item, refuse_input_folder
from ..arrayfile import read_arrays, write_arrays
from .reduce import Chunk
from .stages import pass_kind
from .tasks import Dest, Keyed, SharedArray, Spilled, run_task

__all__ = ["GROUP", "CHECKPOINT_S", "open_cache", "Identities", "identities", "run_pass", "CrashLedger"]

#: Chunks per group: a Dask task reduces a group and ships back one set of accumulators.
GROUP = 4
#: Seconds between checkpoints: the groups merged so far are written to the
#: cache as one prefix entry (a killed run loses at most this much work).
#: Chunk results are not written one by one: at 512 x 512, 120 renders wrote
#: 290 MB per run that way (one 17 MB entry per chunk), at 1920 x 1080, 32
#: renders 423 MB; each checkpoint writes one set of accumulators, and the
#: end of a pass one more (its merged result).
CHECKPOINT_S = 5.0


def open_cache(cache_dir: Any, fresh: bool, items: Sequence[Item], info: dict[str, Any]):
    """The :class:`~ese_toolkit.cache.ChunkCache`, or ``None`` (no folder, or array input)."""
    if cache_dir is None or items[0].path is None:
        return None
    from ..cache import ChunkCache

    folder = Path(cache_dir)
    refuse_input_folder(folder, info, what="cache folder", hint="choose another cache folder (or --out, or --no-cache)")
    return ChunkCache(folder, fresh=fresh)


class Identities:
    """The files' identities for cache keys: content hashes remembered in the cache index, or learned from the workers.

    See :mod:`ese_toolkit.cache`: a file's hash is taken from ``index.json``
    when its stat signature still matches; otherwise it is unknown until the
    worker that decodes the file hashes it (:class:`~.reduce.Dest`).
    """

    def __init__(self, items: Sequence[Item], cache: Any) -> None:
        from ..cache import known_hashes
        from ..io.metadata import sidecar_path

        self.cache, self.now = cache, time.time()
        self.index = cache.read_index()
        self.names = [it.name for it in items]
        self.paths = [str(it.path.absolute()) for it in items]
        sides = [sidecar_path(it.path) for it in items]
        self.sides = [None if sp is None else str(sp.absolute()) for sp in sides]
        self.image = known_hashes(self.paths, self.index, now=self.now)
        self.side = known_hashes(self.sides, self.index, now=self.now)
        self.where = {p: ("image", i) for i, p in enumerate(self.paths)}
        self.where.update({p: ("side", i) for i, p in enumerate(self.sides) if p is not None})
        self.changed = False

    def of(self, i: int) -> list[Any] | None:
        """``[name, image hash, sidecar hash]`` of item ``i``, or ``None`` while a hash is unknown."""
        if self.image[i] is None or self.side[i] is None:
            return None
        return [self.names[i], self.image[i], self.side[i]]

    def known(self, items: Sequence[Item]) -> tuple[tuple[str | None, str | None], ...]:
        return tuple((self.image[it.index], self.side[it.index]) for it in items)

    def learn(self, hashes: Sequence[tuple[str, str]]) -> None:
        """Hashes a worker computed: used for the next pass and remembered in the index."""
        from ..cache import stat_signature

        for path, h in hashes:
            kind, i = self.where.get(path, (None, -1))
            if kind is None:
                continue
            (self.image if kind == "image" else self.side)[i] = h
            sig = stat_signature(path, now=self.now)
            if sig is not None:
                self.index[path] = [*sig, h]
                self.changed = True

    def hash_unknown(self) -> None:
        """Hash, here, every file whose hash is unknown (for backends whose workers cannot key chunks)."""
        from concurrent.futures import ThreadPoolExecutor

        from ..cache import hash_file

        todo = [p for p, h in zip(self.paths, self.image) if h is None] + [p for p, h in zip(self.sides, self.side) if h is None and p]
        with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as ex:
            self.learn(list(zip(todo, ex.map(hash_file, todo))))

    def save(self) -> None:
        if self.changed:
            self.cache.write_index(self.index)
            self.changed = False


def identities(items: Sequence[Item], cache: Any) -> Identities | None:
    """The :class:`Identities` of ``items`` (``None`` without a cache)."""
    return None if cache is None else Identities(items, cache)


def _prefix_chunk(chunks: Sequence[Chunk], m: int) -> Chunk:
    """The first ``m`` chunks as one (the items a prefix entry covers)."""
    return Chunk(tuple(it for c in chunks[:m] for it in c.items))


class CrashLedger:
    """Counts the worker deaths each item caused; an item that caused two is skipped.

    Used as ``on_crash`` of :func:`ese_toolkit.parallel.map_chunks`: tasks
    whose chunks hold such an item run again with it in their ``crashed``
    map, reason ``decoder crashed (signal N)``.
    """

    def __init__(self) -> None:
        self.deaths: Counter[int] = Counter()
        self.reasons: dict[int, str] = {}

    def __call__(self, tasks: list[Any], crashes: list[tuple[int | None, int]]) -> list[Any]:
        for token, sig in crashes:
            if token is None:
                continue
            self.deaths[token] += 1
            if self.deaths[token] >= 2:
                self.reasons[token] = f"decoder crashed (signal {sig})"
        return [self.amend(t) for t in tasks]

    def amend(self, task: tuple[Any, ...]) -> tuple[Any, ...]:
        chunks, folded, crashed, *rest = task
        mine = {it.index: self.reasons[it.index] for c in chunks for it in c.items if it.index in self.reasons}
        return (chunks, folded, {**crashed, **mine}, *rest) if mine else task


@dataclass
class _Plan:
    """Per group: ``(end, steps)``; a step is ``("cache" | "task", chunk indices, folded)``."""

    groups: list[tuple[int, list[tuple[str, tuple[int, ...], bool]]]]
    tasks: list[tuple[Any, ...]]
    sizes: list[int]


def _plan(chunks: Sequence[Chunk], start: int, cached: list[bool], *, remote: bool, dest: Any = None) -> _Plan:
    """Which chunks come from the cache (entries an older run left) and how the others are grouped into tasks.

    A remote task folds a whole group into one result.
    """
    plan = _Plan([], [], [])
    for g0 in range(start, len(chunks), GROUP):
        group = range(g0, min(len(chunks), g0 + GROUP))
        steps: list[tuple[str, tuple[int, ...], bool]] = []
        run: list[int] = []

        def flush() -> None:
            if not run:
                return
            units = [tuple(run)] if remote else [(ci,) for ci in run]
            for u in units:
                folded = remote and len(u) == len(group)
                steps.append(("task", u, folded))
                dests = None if folded or dest is None else tuple(dest(ci, chunks[ci]) for ci in u)
                plan.tasks.append((tuple(chunks[ci] for ci in u), folded, {}, dests))
                plan.sizes.append(sum(len(chunks[ci].items) for ci in u))
            run.clear()

        for ci in group:
            if cached[ci]:
                flush()
                steps.append(("cache", (ci,), False))
            else:
                run.append(ci)
        flush()
        plan.groups.append((group.stop, steps))
    return plan


def _stored_prefix(cache: Any, stage: str, keys: list[str | None], chunks: Sequence[Chunk]) -> tuple[int, Any]:
    """The longest stored prefix that still matches the chunks: whole groups merged in order, or every chunk (a pass's result)."""
    kind = pass_kind(stage)
    for pkeys, arrays in (cache.load_prefixes(stage) if cache is not None else ()):
        m = len(pkeys)
        if m and (m % GROUP == 0 or m == len(keys)) and pkeys == keys[:m]:
            r = kind.from_arrays(arrays, _prefix_chunk(chunks, m))
            if r is not None:
                return m, kind.fold([r])  # a writable copy of the mapped file
    return 0, kind.empty()


def _outputs(tasks: list[Any], state: dict[str, Any], *, workers: int | None, dask: Any, advance: Any, sizes: list[int], ledger: CrashLedger) -> Iterator[Any]:
    """Task results in order, from Dask or local processes."""
    if dask is not None:
        from ..dask_backend import map_chunks_dask

        return map_chunks_dask(run_task, tasks, state=state, dask=dask, workers=workers, progress=advance, sizes=sizes)
    from ..parallel import map_chunks

    return map_chunks(run_task, tasks, state=state, workers=workers, progress=advance, sizes=sizes, on_crash=ledger)


class _Transport:
    """Where pool workers put their results, and the spec arrays they map (one scratch folder per pass).

    Results go to a scratch file in ``/dev/shm`` (memory) deleted once
    merged (in this process: they stay in memory); with a cache, a chunk
    whose key is not known yet is keyed by its worker. Spec arrays over
    64 kB (the reference) are written there once instead of being pickled
    with every task.
    """

    def __init__(self, cache: Any, keys: list[str | None], stage: str, *, pool: bool, idents: Identities | None) -> None:
        self.cache, self.keys, self.stage, self.pool, self.idents = cache, keys, stage, pool, idents
        self.dir: str | None = None
        if pool:
            shm = "/dev/shm"
            base = shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None
            self.dir = tempfile.mkdtemp(prefix="ese-run-", dir=base)

    def spec(self, spec: PassSpec) -> PassSpec:
        if self.dir is None:
            return spec

        def shared(name: str, a: np.ndarray) -> Any:
            if a.nbytes <= 1 << 16:
                return a
            return SharedArray(str(write_arrays(os.path.join(self.dir, f"spec-{name}.arr"), {"a": a})))

        return spec.replace_arrays(shared)

    def dest(self, ci: int, chunk: Chunk) -> Dest | None:
        scratch = None if self.dir is None else os.path.join(self.dir, f"{self.stage}-{ci}.arr")
        if self.cache is not None and self.keys[ci] is None:  # reaches the cache at a checkpoint: its worker keys it
            return Dest(scratch, scratch=True, cache_dir=str(self.cache.folder), known=self.idents.known(chunk.items), reuse=not self.cache.fresh)
        return None if scratch is None else Dest(scratch, scratch=True)

    def close(self) -> None:
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)


def _tail(chunks: Sequence[Chunk]) -> int:
    """The first chunk of the last group: the longest prefix of whole groups renders appended later leave valid (they change the last chunk)."""
    return (len(chunks) - 1) // GROUP * GROUP if chunks else 0


def _keys(cache: Any, idents: Identities | None, chunks: Sequence[Chunk], opts: dict[str, Any], *, dask: Any) -> list[str | None]:
    """Each chunk's cache key, ``None`` while a file's hash is unknown (its worker then keys it)."""
    from ..cache import chunk_key

    # Files the index does not know are hashed here only when something
    # could be reused (a first run leaves it to the workers), or when the
    # workers are remote and cannot key chunks into a client-side cache.
    if dask is not None or cache.holds_entries():
        idents.hash_unknown()
    keys: list[str | None] = []
    for c in chunks:
        ids = [idents.of(it.index) for it in c.items]
        keys.append(None if any(x is None for x in ids) else chunk_key(opts, ids))
    return keys


def run_pass(
    stage: str,
    chunks: Sequence[Chunk],
    spec: PassSpec | dict[str, Any],
    *,
    workers: int | None,
    dask: Any,
    cache: Any,
    idents: Identities | None,
    progress: Any,
    description: str,
    ledger: CrashLedger | None = None,
) -> tuple[Any, dict[str, int]]:
    """Reduce every chunk of one pass, from the cache where possible; merged in a fixed order.

    ``spec``: the pass's :class:`~ese_toolkit.spec.PassSpec` (a mapping of
    its fields is converted, :func:`~ese_toolkit.spec.pass_spec`); the cache
    key is derived from its keyed fields. Returns the merged result and
    ``{"reused": renders from the cache, "total": renders}``. ``ledger``
    carries the files that crashed workers from one pass to the next.
    """
    spec = pass_spec(stage, spec)
    ledger = CrashLedger() if ledger is None else ledger
    opts = None if cache is None else spec.key_options(__version__)
    keys = [None] * len(chunks) if cache is None else _keys(cache, idents, chunks, opts, dask=dask)
    start, total = _stored_prefix(cache, stage, keys, chunks)
    reused = sum(len(c.items) for c in chunks[:start])
    cached = [k is not None and cache.has(k) for k in keys]
    transport = _Transport(cache, keys, stage, pool=dask is None and (workers is None or workers > 1), idents=idents)
    plan = _plan(chunks, start, cached, remote=dask is not None, dest=None if dask is not None else transport.dest)
    plan.tasks = [ledger.amend(t) for t in plan.tasks]
    advance, close = progress_callback(progress, sum(len(c.items) for c in chunks), description)
    if advance and reused:
        advance(reused)
    run = _Merger(spec, chunks, cache, keys, advance, idents, saved=start)
    run.reused = reused
    outputs = None
    try:
        task_state = {"spec": transport.spec(spec), "key_opts": opts}
        outputs = _outputs(plan.tasks, task_state, workers=workers, dask=dask, advance=advance, sizes=plan.sizes, ledger=ledger)
        for done, steps in plan.groups:
            run.kind.merge(total, run.group(steps, outputs))
            run.checkpoint(total, done)
        run.finish(total)
    finally:
        if outputs is not None:
            outputs.close()
        close()
        transport.close()
        release_background_imports()  # a pass without tasks (all cached) never started the pool's
        if idents is not None:
            idents.save()
    return total, {"reused": run.reused, "total": sum(len(c.items) for c in chunks)}


class _Merger:
    """Merges one pass's groups in order, reading the cache as it goes and writing it at checkpoints."""

    def __init__(self, spec: PassSpec, chunks: Sequence[Chunk], cache: Any, keys: list[str | None], advance: Any,
                 idents: Identities | None = None, *, saved: int = 0) -> None:
        self.spec, self.chunks, self.cache, self.keys, self.advance = spec, chunks, cache, keys, advance
        self.stage, self.idents = spec.stage, idents
        self.kind = pass_kind(spec.stage)
        self.store_failed = False
        self.reused = 0
        self.last_checkpoint = time.monotonic()
        self.full_groups = _tail(chunks)
        self.saved = saved  # chunks the stored prefix covers

    def group(self, steps: list[tuple[str, tuple[int, ...], bool]], outputs: Iterator[Any]) -> Any:
        acc = self.kind.empty()
        for kind, unit, folded in steps:
            if kind == "cache":
                self.kind.merge(acc, self._cached(unit[0]))
                continue
            out = next(outputs)
            for ci, r in zip(unit, [out] if folded else out):
                if isinstance(r, Spilled):
                    r = self._spilled(ci, r)
                elif isinstance(r, Keyed):
                    r = self._keyed(ci, r)
                self.kind.merge(acc, r)
        return acc

    def _reduce(self, ci: int) -> Any:
        return self.kind.reduce(self.chunks[ci], **self.spec.kwargs())

    def _write(self, fn: Any) -> None:
        """Write to the cache; a cache that cannot be written (a full disk) only costs its reuse."""
        try:
            fn()
        except OSError as exc:
            if not self.store_failed:
                import warnings

                warnings.warn(f"cache not written ({exc.strerror or exc}): this run will not be resumable", RuntimeWarning, stacklevel=3)
            self.store_failed = True

    def _keyed(self, ci: int, k: Keyed) -> Any:
        self.keys[ci] = k.key
        self.idents.learn(k.hashes)
        return k.result

    def _spilled(self, ci: int, s: Spilled) -> Any:
        """A result a worker wrote: mapped, not copied (merging copies what it keeps)."""
        try:
            r = self.kind.from_arrays(read_arrays(s.path), self.chunks[ci])
        except (OSError, ValueError):
            r = None
        if s.scratch:
            try:
                os.unlink(s.path)
            except OSError:
                pass
        if s.key is not None:
            self.keys[ci] = s.key
            self.idents.learn(s.hashes)
        if r is None:  # cannot happen unless the disk is full: compute it here
            r = self._reduce(ci)
        elif not s.scratch:
            self.cache.used.add(self.keys[ci])
            if s.reused:
                self.reused += len(self.chunks[ci].items)
        return r

    def _cached(self, ci: int) -> Any:
        chunk = self.chunks[ci]
        r = self.kind.from_arrays(self.cache.load(self.keys[ci]), chunk)
        if r is None:  # damaged entry: compute it here
            r = self._reduce(ci)
        else:
            self.reused += len(chunk.items)
        if self.advance:
            self.advance(len(chunk.items))
        return r

    def checkpoint(self, total: Any, done: int) -> None:
        """After the group ending at chunk ``done``: store the merged prefix every :data:`CHECKPOINT_S` s and at the last full group."""
        if self.cache is None or done % GROUP or done > self.full_groups or done <= self.saved:
            return
        if done < self.full_groups and time.monotonic() - self.last_checkpoint < CHECKPOINT_S:
            return
        self._save(total, done)

    def finish(self, total: Any) -> None:
        """At the end of the pass: store its merged result as the prefix of every chunk (what a rerun maps)."""
        if self.cache is not None and self.saved < len(self.chunks):
            self._save(total, len(self.chunks))

    def _save(self, total: Any, done: int) -> None:
        keys = self.keys[:done]
        if any(k is None for k in keys):  # a chunk its worker could not key (a full disk): no prefix
            return
        self._write(lambda: self.cache.save_prefix(self.stage, keys, self.kind.to_arrays(total, _prefix_chunk(self.chunks, done))))
        self.saved, self.last_checkpoint = done, time.monotonic()
