"""The kinds of pass the runner executes, by stage name: a chunk reduction with its merge and its cache form; and the riders.

:func:`~.runner.run_pass` knows nothing of what a pass accumulates: it asks
:func:`pass_kind` for the stage's :class:`PassKind` (the analysis' ``"mean"``
and ``"error"`` passes of :mod:`.reduce`, the bias gate's ``"gates"`` pass of
:mod:`ese_toolkit.gates.stream`, self-convergence's ``"selfconv"``), so every
command gets the pool, Dask, the cache and crash recovery from one runner.
A kind whose module is not imported yet (a fresh Dask worker) is imported on
first use (:data:`LAZY`).

Riders: the ``"error"`` pass can feed other accumulators from its own
decode (:class:`Rider`, :func:`register_rider`): self-convergence
(``"selfconv"``, :mod:`ese_toolkit.rates.stream`) and the bias gate's
moments, so that ``convergence`` and ``compare`` decode each render once.
A rider's chunk result is that of a pass kind (``Rider.kind``), merged and
cached with it (``ChunkResult.riders``; the riders and their options are
fields of the error pass's spec, :class:`ese_toolkit.spec.ErrorPass`, so of
its cache key); without riders the error pass's numbers and cache form are
what they were. :class:`Riders`
asks :func:`ese_toolkit.analysis.analyze` for them and receives their
merged results.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .reduce import STAGES, Chunk, ChunkResult, accumulator_bytes, error_chunk, from_arrays, merge, to_arrays

__all__ = ["PassKind", "LAZY", "register_pass", "pass_kind", "Rider", "RIDERS_LAZY", "register_rider", "rider", "Riders"]


@dataclass(frozen=True)
class PassKind:
    """One kind of pass: ``reduce(chunk, crashed=..., **state)`` gives a chunk result; results merge in chunk order.

    ``empty()`` is the result of no chunk; ``merge(acc, r)`` folds ``r``
    into ``acc`` in place; ``to_arrays(r, chunk)`` / ``from_arrays(d, chunk)``
    are the cache form (``from_arrays`` returns ``None`` for a damaged
    entry); ``nbytes(r)`` the size of its image-sized accumulators.
    """

    reduce: Callable[..., Any]
    empty: Callable[[], Any]
    merge: Callable[[Any, Any], None]
    to_arrays: Callable[[Any, Chunk], dict[str, np.ndarray]]
    from_arrays: Callable[[Mapping[str, np.ndarray] | None, Chunk], Any]
    nbytes: Callable[[Any], int]

    def fold(self, results: Iterable[Any]) -> Any:
        """The merge of ``results`` in order."""
        acc = self.empty()
        for r in results:
            self.merge(acc, r)
        return acc


@dataclass(frozen=True)
class Rider:
    """An accumulator the error pass feeds from its own decode (:func:`~.reduce.error_chunk`'s ``observe``).

    ``start(state)`` gives one chunk's accumulator from the pass state (the
    error pass's keys and the rider's own, ``<name>_<key>``);
    ``feed(acc, item, planes, time, spp, digest)`` adds a decoded render
    (the reference's pixels included: a rider skips them itself when it
    should); ``skip(acc, item, reason)`` records one the pass skipped;
    ``finish(acc)`` is the chunk result, of the pass kind named ``kind``
    (:func:`pass_kind`), which merges and caches it.
    """

    kind: str
    start: Callable[[Mapping[str, Any]], Any]
    feed: Callable[..., None]
    skip: Callable[[Any, Any, str], None]
    finish: Callable[[Any], Any]


_RIDERS: dict[str, Rider] = {}
#: Rider name -> the module that registers it (imported on first use, as :data:`LAZY`).
RIDERS_LAZY: dict[str, str] = {"selfconv": "ese_toolkit.rates.stream", "gates": "ese_toolkit.gates.candidate"}


def _register(table: dict[str, Any], name: str, value: Any, cls: type, arg: str) -> None:
    """``table[name] = value``; ``TypeError`` unless ``value`` is a ``cls`` (the argument called ``arg``)."""
    if not isinstance(value, cls):
        raise TypeError(f"{arg} must be a {cls.__name__}; got {type(value).__name__}")
    table[name] = value


def _lookup(table: dict[str, Any], lazy: Mapping[str, str], name: str, what: str) -> Any:
    """``table[name]``, importing the module ``lazy`` names for it first; ``ValueError`` naming the known ones."""
    if name not in table and name in lazy:
        importlib.import_module(lazy[name])
    try:
        return table[name]
    except KeyError:
        raise ValueError(f"unknown {what} {name!r}; known: {sorted({*table, *lazy})}") from None


def register_rider(name: str, r: Rider) -> None:
    """Make ``r`` the rider called ``name``."""
    _register(_RIDERS, name, r, Rider, "r")


def rider(name: str) -> Rider:
    """The :class:`Rider` called ``name``."""
    return _lookup(_RIDERS, RIDERS_LAZY, name, "rider")


class _Observer:
    """One chunk's riders, fed by :func:`~.reduce.error_chunk` (its ``observe``)."""

    def __init__(self, names: Iterable[str], state: Mapping[str, Any]) -> None:
        self.riders = {nm: rider(nm) for nm in names}
        self.accs = {nm: r.start(state) for nm, r in self.riders.items()}

    def feed(self, item: Any, planes: tuple[np.ndarray, ...], t: Any, spp: Any, digest: str) -> None:
        for nm, r in self.riders.items():
            r.feed(self.accs[nm], item, planes, t, spp, digest)

    def skip(self, item: Any, why: str) -> None:
        for nm, r in self.riders.items():
            r.skip(self.accs[nm], item, why)

    def results(self) -> dict[str, Any]:
        return {nm: r.finish(self.accs[nm]) for nm, r in self.riders.items()}


def _error_pass(chunk: Chunk, *, riders: tuple[str, ...] = (), **state: Any) -> ChunkResult:
    """:func:`~.reduce.error_chunk` with ``riders`` fed from its decode (the keys ``<rider>_<key>`` are the riders')."""
    theirs = tuple(f"{nm}_" for nm in {*_RIDERS, *RIDERS_LAZY})
    own = {k: v for k, v in state.items() if not k.startswith(theirs)}
    if not riders:
        return error_chunk(chunk, **own)
    observer = _Observer(riders, state)
    res = error_chunk(chunk, observe=observer, **own)
    res.riders = observer.results()
    return res


def _merge_riding(acc: ChunkResult, r: ChunkResult) -> None:
    """:func:`~.reduce.merge`, and each rider's result by its own kind's merge."""
    merge(acc, r)
    for nm, x in r.riders.items():
        kind = pass_kind(rider(nm).kind)
        kind.merge(acc.riders.setdefault(nm, kind.empty()), x)


def _riding_to_arrays(r: ChunkResult, chunk: Chunk) -> dict[str, np.ndarray]:
    """:func:`~.reduce.to_arrays`, plus each rider's cache form under ``<name>.``."""
    d = to_arrays(r, chunk)
    if r.riders:
        d["riders"] = np.asarray(list(r.riders), dtype=str)
    for nm, x in r.riders.items():
        d.update({f"{nm}.{k}": v for k, v in pass_kind(rider(nm).kind).to_arrays(x, chunk).items()})
    return d


def _riding_from_arrays(d: Mapping[str, np.ndarray] | None, chunk: Chunk) -> ChunkResult | None:
    """The inverse of :func:`_riding_to_arrays`; ``None`` for a damaged entry (a rider's included)."""
    r = from_arrays(d, chunk)
    if r is None or "riders" not in d:
        return r
    for nm in (str(x) for x in np.asarray(d["riders"]).reshape(-1)):
        try:
            kind = pass_kind(rider(nm).kind)
        except ValueError:
            return None
        x = kind.from_arrays({k[len(nm) + 1:]: v for k, v in d.items() if k.startswith(f"{nm}.")}, chunk)
        if x is None:
            return None
        r.riders[nm] = x
    return r


def _riding_bytes(r: ChunkResult) -> int:
    return accumulator_bytes(r) + sum(pass_kind(rider(nm).kind).nbytes(x) for nm, x in r.riders.items())


_KINDS: dict[str, PassKind] = {
    name: PassKind(fn, ChunkResult, merge, to_arrays, from_arrays, accumulator_bytes) for name, fn in STAGES.items()
}
_KINDS["error"] = PassKind(_error_pass, ChunkResult, _merge_riding, _riding_to_arrays, _riding_from_arrays, _riding_bytes)
#: Stage name -> the module that registers it (imported on first use).
LAZY: dict[str, str] = {"gates": "ese_toolkit.gates.stream", "selfconv": "ese_toolkit.rates.stream"}


def register_pass(name: str, kind: PassKind) -> None:
    """Make ``kind`` the pass of stage ``name``."""
    _register(_KINDS, name, kind, PassKind, "kind")


def pass_kind(name: str) -> PassKind:
    """The :class:`PassKind` of stage ``name``.

    Examples
    --------
    >>> pass_kind("error").empty().mse
    []
    """
    return _lookup(_KINDS, LAZY, name, "pass stage")


class Riders:
    """The riders one :func:`ese_toolkit.analysis.analyze` call feeds from its error pass, and their merged results.

    ``Riders({"selfconv": {}})`` asks for self-convergence against the
    analysis' reference; a rider's options go as ``{name: {key: value}}``
    (they enter the pass state as ``<name>_<key>``, and so the cache key).
    After the analysis, :attr:`results` maps each name to its merged result
    (``None`` when no chunk fed it). A reference-less analysis feeds them
    too (its error pass then decodes instead of reading pass 1's scalar images).

    Examples
    --------
    >>> Riders({"selfconv": {}}).state()
    {'riders': ('selfconv',)}
    """

    def __init__(self, wanted: Mapping[str, Mapping[str, Any]]) -> None:
        if not isinstance(wanted, Mapping):
            raise TypeError(f"wanted must map rider names to their options; got {type(wanted).__name__}")
        for nm in wanted:
            rider(nm)  # ValueError for an unknown name, now
        self.wanted = {nm: dict(opts) for nm, opts in wanted.items()}
        self.results: dict[str, Any] = {}

    def state(self) -> dict[str, Any]:
        """The keys the error pass's state gains: ``riders`` and each rider's ``<name>_<key>``."""
        out: dict[str, Any] = {"riders": tuple(self.wanted)}
        for nm, opts in self.wanted.items():
            out.update({f"{nm}_{k}": v for k, v in opts.items()})
        return out

    def take(self, merged: ChunkResult) -> None:
        """Keep the riders' merged results of the error pass ``merged``."""
        self.results = {nm: merged.riders.get(nm) for nm in self.wanted}
