"""Every number analyze, check, compare and convergence produce on the committed fixtures is bit for bit the recorded one.

The record, ``tests/golden/digests.json``, was written by
``python tests/golden/digest.py --write`` at commit 65d2f07 (before issue
18's restructure). A deliberate change of a number rewrites it in the same
commit, with the reason and the size of the change in the commit message.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent / "golden"
_spec = importlib.util.spec_from_file_location("ese_golden_digest", _HERE / "digest.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)
RECORD = json.loads((_HERE / "digests.json").read_text())


def _diff(a, b, path=""):
    """The paths where two digest trees differ (at most 20)."""
    out = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k, "<missing>"), b.get(k, "<missing>"), f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            out += _diff(x, y, f"{path}[{i}]")
    elif a != b:
        out.append(f"{path}: recorded {str(a)[:40]}, now {str(b)[:40]}")
    return out[:20]


@pytest.mark.parametrize("case", sorted(golden.CASES))
def test_bit_identical_to_the_record(case):
    now = json.loads(json.dumps(golden.digests(case)))
    diff = _diff(RECORD[case], now, case)
    assert not diff, "\n".join(diff)


def test_the_digest_sees_one_bit():
    import numpy as np

    a = np.linspace(0.0, 1.0, 7)
    b = a.copy()
    b[3] = np.nextafter(b[3], 2.0)
    assert golden._digest(a) != golden._digest(b)
    assert golden._digest({"x": 0.1}) != golden._digest({"x": np.nextafter(0.1, 1.0)})
