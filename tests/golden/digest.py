"""Digests of every number the four commands produce on the committed fixtures (issue 18's bit-identity guard).

``python -m tests.golden.digest --write`` (from the project root) records
``tests/golden/digests.json``; ``tests/test_golden.py`` recomputes the digests
and compares them. A digest is the SHA-256 of an array's dtype, shape and bytes
(a float's ``repr``), so a change in any bit of any output shows; paths,
timings measured now, version strings and free text are left out.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CASES", "digests", "main"]

ROOT = Path(__file__).resolve().parents[2]
FIX = ROOT / "fixtures"
OUT = Path(__file__).with_name("digests.json")
#: Fields that are not results: where and when, and prose.
_SKIP = {"files", "skipped", "options", "messages", "toolkit_version", "version", "inputs", "warnings", "method", "path", "paths",
         "created", "elapsed_s", "source", "label", "reference_label"}


def _digest(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        if a.dtype == object:
            a = np.asarray([str(v) for v in a.ravel().tolist()])
        h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode() + a.tobytes()).hexdigest()[:16]
        return h
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    if isinstance(x, str) or x is None:
        return x
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _digest(getattr(x, f.name)) for f in dataclasses.fields(x) if f.name not in _SKIP}
    if isinstance(x, dict):
        return {str(k): _digest(v) for k, v in x.items() if str(k) not in _SKIP}
    if isinstance(x, (list, tuple)):
        return [_digest(v) for v in x]
    if hasattr(x, "columns") and hasattr(x, "to_numpy"):  # a pandas table: one digest per column
        return {str(c): _digest(np.asarray(x[c].to_numpy())) for c in x.columns}
    if hasattr(x, "to_dict"):
        return _digest(x.to_dict())
    return type(x).__name__


def _analyze() -> Any:
    import ese_toolkit as ese

    return ese.analyze(FIX / "cbox_path" / "renders", FIX / "cbox_path" / "reference.exr", workers=1)


def _analyze_paper() -> Any:
    import ese_toolkit as ese

    return ese.analyze(FIX / "cbox_ptracer" / "renders", None, convention="paper", workers=1)


def _check() -> Any:
    from ese_toolkit.gates import check

    return check(FIX / "cbox_path" / "renders", FIX / "cbox_path" / "reference.exr", workers=1)


def _check_biased() -> Any:
    from ese_toolkit.gates import check

    return check(FIX / "luxcore" / "clamped" / "renders", FIX / "luxcore" / "clamped" / "reference.exr", workers=1)


def _compare() -> Any:
    import ese_toolkit as ese
    from ese_toolkit.gates import compare

    ref = FIX / "cbox_path" / "reference.exr"
    base = ese.analyze(FIX / "cbox_path" / "renders", ref, workers=1)
    return compare(base, FIX / "cbox_ptracer" / "renders", reference=ref, workers=1)


def _convergence() -> Any:
    import ese_toolkit as ese

    ref = FIX / "cbox_path_spp1" / "reference.exr"
    sets = [FIX / f"cbox_path_spp{s}" / "renders" for s in (1, 2, 4, 8)]
    return ese.convergence(sets, reference=ref, budget="spp", workers=1)


#: name -> the call whose result is digested.
CASES = {"analyze": _analyze, "analyze_paper": _analyze_paper, "check": _check, "check_biased": _check_biased, "compare": _compare,
         "convergence": _convergence}


def digests(name: str) -> Any:
    """The digest tree of one case's result."""
    return _digest(CASES[name]())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = {name: digests(name) for name in CASES}
    if "--write" in argv:
        OUT.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
        print(f"wrote {OUT}")
    else:
        print(json.dumps(out, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
