r"""Sequential looks: a valid way out of "inconclusive" (alpha spending over repeated gate runs).

A CI job that gets "inconclusive", renders more and runs the gate again
has tested twice; at ``alpha`` each time, its false-alarm rate is above
``alpha``. With sequential looks every run of ``ese check`` or ``ese
compare`` into one out folder is one *look* at a growing render set, and
the ``k``-th look tests at its share of the total ``alpha``.

The method
----------
- **Alpha spending.** Look ``k`` tests at ``alpha_k = alpha * s(k)``,
  where the spending function ``s`` (:data:`SPENDING`) sums to at most 1
  over any number of looks. By the union (Bonferroni) bound, the chance
  that *any* look at an unbiased (or unchanged) renderer rejects is at most
  ``sum_k alpha_k <= alpha``, however the looks depend on each other (they
  share renders) [1]_ [2]_. Default ``"basel"``: ``s(k) = 6 / (pi^2 k^2)``
  (the Basel sum ``sum 1/k^2 = pi^2/6``): 60.8% of alpha at the first
  look, 15.2% at the second, 6.8% at the third. ``"geometric"``:
  ``s(k) = 2^-k``.
- **A growing set.** Every render of the previous look must still be in
  the set, with the same content (xxh3-128 digest of the file's bytes; a
  renamed file is found by its digest); otherwise the look is refused.
  The gate, alpha, the spending function, the test's settings and the
  reference's digest must be those of the first look.
- **Repeats spend nothing.** The same set as the previous look repeats
  that look at its alpha (the gates are deterministic, so the verdict is
  the same): a retried CI job costs no alpha.
- **Decided is decided.** After a final verdict (anything but
  "inconclusive"), a look with more renders is refused: looking on after a
  rejection until it goes away would make the rejection meaningless. A
  new question starts a new sequence in a fresh out folder.
- **The bound's scope.** The union bound is exact for look sizes fixed
  in advance (e.g. doubling). When the next size depends on the data
  (the renders a verdict asks for), the look's set size is chosen by the
  renders it tests, and the bound holds approximately; both schedules
  are measured in ``benchmarks/calibrate_gates.py --sequential``
  (``docs/ci.md``, "Sequential looks").

The state (:class:`SequentialState`) is ``sequential.json`` in the out
folder, written atomically; :func:`load_state`, :func:`next_look` and
:func:`record` are pure steps the CLI's :func:`begin_look` and
:func:`finish_look` wrap.

References
----------
.. [1] K. K. G. Lan, D. L. DeMets. Discrete sequential boundaries for
   clinical trials. Biometrika 70(3), 1983.
.. [2] C. Jennison, B. W. Turnbull. Group Sequential Methods with
   Applications to Clinical Trials. Chapman & Hall/CRC, 2000.

Examples
--------
>>> s = new_state("check", alpha=0.01)
>>> files = (("a.exr", "d1"), ("b.exr", "d2"))
>>> k, a = next_look(s, files)
>>> k, round(a, 6)
(1, 0.006079)
>>> s = record(s, files, verdict="inconclusive", final=False)
>>> next_look(s, files + (("c.exr", "d3"),))[0]
2
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .._json import jsonable
from .._validate import check_choice, check_positive_int, check_probability
from ..errors import InputError

__all__ = [
    "SPENDING", "STATE_FILE", "FORMAT", "Look", "SequentialState", "LookPlan", "spend", "spent", "new_state", "next_look",
    "record", "load_state", "save_state", "render_files", "reference_digest", "begin_look", "outcome", "finish_look", "look_fields",
]

#: The state's file name in the out folder.
STATE_FILE = "sequential.json"
#: Bumped when what ``sequential.json`` holds changes.
FORMAT = 1


def _basel(k: int) -> float:
    return 6.0 / (math.pi**2 * k**2)


def _geometric(k: int) -> float:
    return 0.5**k


#: Spending functions by name: ``s(k)``, the share of alpha look ``k`` (1-based) tests at; each sums to 1 over k >= 1.
SPENDING: dict[str, Callable[[int], float]] = {"basel": _basel, "geometric": _geometric}


def spend(k: int, alpha: float, *, spending: str = "basel") -> float:
    """The level of look ``k``: ``alpha * s(k)``.

    Examples
    --------
    >>> round(spend(1, 0.01), 6), round(spend(2, 0.01), 6)
    (0.006079, 0.00152)
    >>> spend(3, 0.01, spending="geometric")
    0.00125
    """
    k = check_positive_int("look", k)
    alpha = check_probability("alpha", alpha)
    check_choice("spending", spending, SPENDING)
    return alpha * SPENDING[spending](k)


def spent(k: int, alpha: float, *, spending: str = "basel") -> float:
    """The alpha spent by looks ``1..k``: ``sum_j alpha_j`` (below ``alpha`` for every ``k``).

    Examples
    --------
    >>> spent(100, 0.01) < 0.01
    True
    """
    return float(sum(spend(j, alpha, spending=spending) for j in range(1, check_positive_int("look", k) + 1)))


@dataclass(frozen=True)
class Look:
    """One recorded look: its number, the set's size and digest, the verdict and the level it was tested at."""

    look: int
    n_renders: int
    digest: str
    verdict: str
    alpha_look: float
    final: bool

    def to_dict(self) -> dict[str, Any]:
        """The look as JSON."""
        return {"look": self.look, "n_renders": self.n_renders, "digest": self.digest, "verdict": self.verdict,
                "alpha_look": self.alpha_look, "final": self.final}


@dataclass(frozen=True, eq=False)
class SequentialState:
    """The looks so far of one sequence (``sequential.json``).

    ``gate`` is ``"check"`` or ``"compare"``; ``alpha`` the total level;
    ``settings`` the test's settings (with the reference's digest), fixed at
    the first look; ``history`` one :class:`Look` per look; ``files`` the
    ``(name, digest)`` of the last look's renders.
    """

    gate: str
    alpha: float
    spending: str = "basel"
    settings: Mapping[str, Any] = field(default_factory=dict)
    history: tuple[Look, ...] = ()
    files: tuple[tuple[str, str], ...] = ()

    @property
    def looks(self) -> int:
        """Looks recorded so far."""
        return len(self.history)

    @property
    def alpha_spent(self) -> float:
        """Sum of the recorded looks' levels."""
        return float(sum(lk.alpha_look for lk in self.history))

    @property
    def decided(self) -> bool:
        """The last look reached a final verdict."""
        return bool(self.history) and self.history[-1].final

    def to_dict(self) -> dict[str, Any]:
        """The JSON state."""
        return jsonable({
            "format": FORMAT, "gate": self.gate, "alpha_total": self.alpha, "spending": self.spending,
            "alpha_spent": self.alpha_spent, "looks": self.looks, "decided": self.decided, "settings": dict(self.settings),
            "history": [lk.to_dict() for lk in self.history], "files": [{"name": n, "digest": d} for n, d in self.files],
        })

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SequentialState:
        """Inverse of :meth:`to_dict`."""
        hist = tuple(Look(int(h["look"]), int(h["n_renders"]), str(h["digest"]), str(h["verdict"]), float(h["alpha_look"]), bool(h["final"]))
                     for h in d["history"])
        files = tuple((str(f["name"]), str(f["digest"])) for f in d["files"])
        return cls(str(d["gate"]), float(d["alpha_total"]), str(d["spending"]), dict(d.get("settings") or {}), hist, files)


def new_state(gate: str, *, alpha: float, spending: str = "basel", settings: Mapping[str, Any] | None = None) -> SequentialState:
    """An empty sequence of ``gate`` (``"check"`` or ``"compare"``) at total level ``alpha``."""
    check_choice("gate", gate, ("check", "compare"))
    check_choice("spending", spending, SPENDING)
    return SequentialState(gate, check_probability("alpha", alpha), spending, jsonable(dict(settings or {})))


def _set_digest(files: Sequence[tuple[str, str]]) -> str:
    import xxhash

    h = xxhash.xxh3_128()
    for d in sorted(d for _, d in files):
        h.update(d.encode() + b"\n")
    return h.hexdigest()


def _missing(previous: Sequence[tuple[str, str]], files: Sequence[tuple[str, str]]) -> list[str]:
    """The previous look's renders that are not in ``files`` (matched by digest, so a renamed file is found)."""
    have: dict[str, int] = {}
    for _, d in files:
        have[d] = have.get(d, 0) + 1
    gone = []
    for name, d in previous:
        if have.get(d, 0):
            have[d] -= 1
        else:
            gone.append(name)
    return gone


def next_look(state: SequentialState, files: Sequence[tuple[str, str]]) -> tuple[int, float]:
    """The number and level ``(k, alpha_k)`` of a look at ``files`` (``(name, digest)`` pairs).

    The same set as the last look repeats it (same ``k`` and level).

    Raises
    ------
    InputError
        The set does not contain the last look's renders, or the sequence
        was decided and the set grew.
    """
    files = tuple(files)
    if not files:
        raise InputError("a sequential look needs at least one render; got none")
    if not state.history:
        return 1, spend(1, state.alpha, spending=state.spending)
    last = state.history[-1]
    if _set_digest(files) == last.digest:
        return last.look, last.alpha_look
    gone = _missing(state.files, files)
    if gone:
        raise InputError(
            f"sequential look {last.look + 1} must see every render of look {last.look}: {len(gone)} of its {last.n_renders} are missing "
            f"or changed (e.g. {gone[0]}); a sequence only grows. Start a new sequence in a fresh out folder"
        )
    if state.decided:
        raise InputError(
            f"the sequence was decided at look {last.look} ({last.verdict}); looking on with more renders would test after the decision. "
            f"Start a new sequence in a fresh out folder"
        )
    k = last.look + 1
    return k, spend(k, state.alpha, spending=state.spending)


def record(state: SequentialState, files: Sequence[tuple[str, str]], *, verdict: str, final: bool) -> SequentialState:
    """The state after a look at ``files`` gave ``verdict`` (``final``: a verdict that ends the sequence).

    A repeat of the last look (same set) replaces it; otherwise the look is appended.
    """
    files = tuple((str(n), str(d)) for n, d in files)
    k, a = next_look(state, files)
    look = Look(k, len(files), _set_digest(files), str(verdict), float(a), bool(final))
    hist = state.history[:-1] if state.history and k == state.history[-1].look else state.history
    return replace(state, history=(*hist, look), files=files)


def load_state(out_dir: str | PathLike) -> SequentialState | None:
    """The sequence recorded in ``out_dir/sequential.json``, or ``None`` when there is none.

    Raises
    ------
    InputError
        The file is damaged or of another format.
    """
    p = Path(out_dir) / STATE_FILE
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
        if d.get("format") != FORMAT:
            raise InputError(f"{p} is of format {d.get('format')!r}, expected {FORMAT}; start a new sequence in a fresh out folder")
        return SequentialState.from_dict(d)
    except (ValueError, KeyError, TypeError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{p} is damaged ({type(exc).__name__}: {exc}); delete it to start a new sequence") from None


def save_state(state: SequentialState, out_dir: str | PathLike) -> Path:
    """Write ``out_dir/sequential.json`` atomically (a temporary file moved into place)."""
    from ..cache import atomic_write_bytes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = out / STATE_FILE
    atomic_write_bytes(p, (json.dumps(state.to_dict(), indent=2, ensure_ascii=False) + "\n").encode())
    return p


def _array_files(x: Any, prefix: str) -> tuple[tuple[str, str], ...]:
    import xxhash

    a = np.asarray(x) if not isinstance(x, (list, tuple)) else None
    items = list(x) if a is None else [a[i] for i in range(a.shape[0])]
    return tuple((f"{prefix}#{i}", xxhash.xxh3_128(np.ascontiguousarray(v, dtype=np.float64).tobytes()).hexdigest()) for i, v in enumerate(items))


def _saved_files(folder: Path, prefix: str) -> tuple[tuple[str, str], ...]:
    """A saved analysis (``ese analyze --out``): its renders' names and the per-render digests it stored."""
    with np.load(folder / "radial.npz") as z:
        names = [str(s) for s in z["files"]]
    ind = folder / "independence.npz"
    digs = [str(s) for s in np.load(ind)["digests"]] if ind.is_file() else []
    if len(digs) != len(names):
        digs = [f"name:{n}" for n in names]  # older analyses: matched by name only
    return tuple((prefix + n, f"pixels:{d}") for n, d in zip(names, digs))


def render_files(renders: Any, *, prefix: str = "") -> tuple[tuple[str, str], ...]:
    """The ``(name, digest)`` of every render of ``renders``: a folder, glob or list of paths, a saved analysis, or arrays.

    Files are named by their file name and digested with xxh3-128 over their
    bytes (and their metadata sidecar's: :func:`ese_toolkit.cache.hash_file`);
    a saved analysis by the per-render pixel digests it stored; arrays by
    ``#i`` and the digest of their float64 values.
    """
    from ..cache import hash_file
    from ..io.discovery import discover_renders, is_pathlike

    if is_pathlike(renders) and (Path(str(renders)) / "summary.json").is_file() and (Path(str(renders)) / "radial.npz").is_file():
        return _saved_files(Path(str(renders)), prefix)
    if is_pathlike(renders) or (isinstance(renders, (list, tuple)) and renders and all(is_pathlike(p) for p in renders)):
        from ..io.metadata import sidecar_path

        paths = discover_renders(renders).paths
        return tuple((prefix + p.name, hash_file(p) + ":" + hash_file(sidecar_path(p))) for p in paths)
    if hasattr(renders, "files") and hasattr(renders, "digests"):  # an Analysis in memory
        return tuple((prefix + str(n), f"pixels:{d}") for n, d in zip(renders.files, renders.digests))
    return _array_files(renders, prefix)


def reference_digest(reference: Any) -> str | None:
    """A digest of a reference: a file's bytes, a folder's renders (:func:`render_files`), an array's values; ``None`` for none."""
    from ..cache import hash_file
    from ..io.discovery import is_pathlike

    if reference is None:
        return None
    if is_pathlike(reference) and Path(str(reference)).is_file():
        return hash_file(reference)
    if is_pathlike(reference):
        return _set_digest(render_files(reference))
    return _set_digest(_array_files([reference], ""))


@dataclass(frozen=True, eq=False)
class LookPlan:
    """A look about to run (:func:`begin_look`): the state before it, the set's files, the look's number and level."""

    state: SequentialState
    files: tuple[tuple[str, str], ...]
    look: int
    alpha_look: float

    @property
    def repeat(self) -> bool:
        """The set is the last look's: the look is repeated and spends nothing."""
        return bool(self.state.history) and self.look == self.state.history[-1].look


def _check_settings(state: SequentialState, gate: str, alpha: float, spending: str, settings: Mapping[str, Any], out: Path) -> None:
    asked = {"gate": gate, "alpha": alpha, "spending": spending, **jsonable(dict(settings))}
    had = {"gate": state.gate, "alpha": state.alpha, "spending": state.spending, **dict(state.settings)}
    changed = [k for k in sorted(set(asked) | set(had)) if asked.get(k) != had.get(k)]
    if changed:
        k = changed[0]
        raise InputError(
            f"sequential look in {out}: {k} was {had.get(k)!r} at look 1 but is {asked.get(k)!r} now; every look of a sequence tests "
            f"with the same settings. Start a new sequence in a fresh out folder"
        )


def _beside(renders: Any) -> Any:
    """The reference found beside a render folder (``ese render``'s layout), or ``None``."""
    from ..errors import EseError
    from ..io.discovery import discover_renders, is_pathlike

    if not is_pathlike(renders):
        return None
    try:
        return discover_renders(renders).reference
    except EseError:
        return None


def begin_look(out_dir: str | PathLike, renders: Any, *, gate: str, alpha: float, spending: str = "basel",
               settings: Mapping[str, Any] | None = None, references: Sequence[Any] = ()) -> LookPlan:
    """Plan the next look of the sequence in ``out_dir`` at ``renders`` (for compare: ``{"baseline": ..., "candidate": ...}``).

    ``settings`` (what the test does), the digests of ``references`` (the
    reference, its std image or runs; and the reference found beside a
    render folder) must equal the first look's; the set must contain the
    last look's renders.

    Raises
    ------
    InputError
        Changed settings, a shrunk or changed set, a decided sequence, a damaged state.
    """
    alpha = check_probability("alpha", alpha)
    check_choice("spending", spending, SPENDING)
    sets = list(renders.items()) if isinstance(renders, Mapping) else [("", renders)]
    files = tuple(f for side, x in sets for f in render_files(x, prefix=f"{side}/" if side else ""))
    digests = [reference_digest(r) for r in (*references, *(_beside(x) for _, x in sets))]
    opts = {**dict(settings or {}), "reference_digests": digests}
    state = load_state(out_dir)
    if state is None:
        state = new_state(gate, alpha=alpha, spending=spending, settings=opts)
    else:
        _check_settings(state, gate, alpha, spending, opts, Path(out_dir))
    k, a = next_look(state, files)
    return LookPlan(state, files, k, a)


def outcome(result: Any) -> tuple[str, bool]:
    """``(verdict, final)`` of a :class:`~.result.CheckResult` or :class:`~.compare.CompareResult` for the record.

    Final is every verdict but an inconclusive one; a compare whose ratio
    is decided but whose bias check is inconclusive is final only when it
    rejected (regression or biased candidate).
    """
    if hasattr(result, "is_inconclusive"):  # compare
        label = result.verdict + (" + biased candidate" if result.biased else "")
        if result.is_inconclusive and result.verdict != "inconclusive":
            label += " + inconclusive bias check"
        return label, bool(result.verdict == "regression" or result.biased or not result.is_inconclusive)
    return str(result.verdict), result.verdict != "inconclusive"


def look_fields(state: SequentialState) -> dict[str, Any]:
    """What a verdict JSON records of the last look: ``look``, ``alpha_look``, ``alpha_spent``, ``alpha_total``, ``spending``, ``sequential``."""
    last = state.history[-1]
    return {
        "look": last.look, "alpha_look": last.alpha_look, "alpha_spent": state.alpha_spent, "alpha_total": state.alpha,
        "spending": state.spending,
        "sequential": {"decided": state.decided, "rule": f"look k tests at alpha x s(k), s = {state.spending!r}; the looks' levels sum to at most alpha (union bound)",
                       "history": [lk.to_dict() for lk in state.history]},
    }


def finish_look(plan: LookPlan, out_dir: str | PathLike, result: Any, *, verdict_paths: Sequence[str | PathLike | None] = ()) -> tuple[SequentialState, str]:
    """Record the planned look's ``result`` (:func:`outcome`) in ``out_dir/sequential.json``; add :func:`look_fields` to each JSON in ``verdict_paths``.

    Returns the new state and a message line for the console.
    """
    from ..cache import atomic_write_bytes

    verdict, final = outcome(result)
    state = record(plan.state, plan.files, verdict=verdict, final=final)
    save_state(state, out_dir)
    fields = look_fields(state)
    for p in verdict_paths:
        if p is not None and Path(p).is_file():
            d = json.loads(Path(p).read_text(encoding="utf-8"))
            atomic_write_bytes(p, (json.dumps(jsonable({**d, **fields}), indent=2, ensure_ascii=False) + "\n").encode())
    return state, _message(plan, state, getattr(result, "renders_needed", None))


def _message(plan: LookPlan, state: SequentialState, needed: int | None) -> str:
    last = state.history[-1]
    head = f"sequential look {last.look} ({last.n_renders} renders), tested at alpha_look = {last.alpha_look:.3g}"
    head += f"; alpha spent {state.alpha_spent:.3g} of {state.alpha:g} ({state.spending} spending)"
    if plan.repeat:
        head += f"; the same renders as look {last.look}: repeated, nothing more spent"
    if last.final:
        return head + f"; decided: {last.verdict} (a look with more renders into this folder is refused)"
    nxt = spend(last.look + 1, state.alpha, spending=state.spending)
    more = f"render about {needed - last.n_renders} more (the verdict asks for about {needed}) " if needed and needed > last.n_renders else "add renders "
    return head + f"; still {last.verdict}: {more}and run again into the same folder (look {last.look + 1} tests at {nxt:.3g})"
