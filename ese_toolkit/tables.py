"""CSV tables from columns, written as pandas' ``to_csv(index=False)`` writes them, without importing pandas.

``ese analyze`` writes ``renders.csv`` and ``ese.csv`` at the end of every
run; importing pandas for that costs about 0.3 s of CPU on a machine whose
two cores are busy with the renders. Readers use pandas as before.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_csv"]


def _cells(values: Sequence[Any] | np.ndarray) -> list[str]:
    """One column's cells: floats in their shortest round-trip form, NaN empty (pandas' defaults)."""
    a = np.asarray(values)
    if a.dtype.kind == "f":  # numpy's shortest form, as pandas formats (per dtype: float32 stays short)
        return ["" if t == "nan" else t for t in a.astype(str).tolist()]
    return [str(x) for x in a.tolist()]


def write_csv(path: str | PathLike, columns: Mapping[str, Sequence[Any] | np.ndarray]) -> Path:
    """Write ``columns`` (name -> equal-length values) as a CSV file with a header row; returns the path.

    The text equals ``pandas.DataFrame(columns).to_csv(path, index=False)``
    for numeric, boolean and string columns.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "t.csv")
    >>> print(write_csv(p, {"file": ["a.exr", "b,c.exr"], "mse": [0.1, float("nan")], "n": [1, 2]}).read_text(), end="")
    file,mse,n
    a.exr,0.1,1
    "b,c.exr",,2
    """
    lengths = {name: len(v) for name, v in columns.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"columns must have equal lengths; got {lengths}")
    cells = [_cells(v) for v in columns.values()]
    p = Path(path)
    with open(p, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(list(columns))
        w.writerows(zip(*cells))
    return p
