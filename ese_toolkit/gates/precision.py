r"""The reference's own accumulation precision: a difference within it never makes a verdict.

A renderer's film sums its ``S`` samples per pixel in floating point and
stores the mean. Each float32 addition rounds with a relative error of at
most the unit roundoff ``u = eps32 / 2 = 2^-24 = 5.96e-8`` (``eps32 = 2^-23 =
1.19e-7``), so the computed sum of ``S`` values carries a relative error of at
most ``gamma_{S-1} = (S - 1) u / (1 - (S - 1) u)``, about ``S u = S eps32 / 2``
(Higham [1]_, eq. 4.4); the division by ``S`` and the storage round once more
each. For *random* rounding errors the error grows as a random walk, about
``sqrt(S) u`` (``sqrt(S) eps32`` is a safe typical figure), but a pixel that
every sample sees at the same value (a constant emitter, a texture, a
deterministic camera ray) adds the same ``x`` again and again: while the
running sum stays within one binade the rounding errors repeat with the same
sign, and the error grows linearly. Measured (float32 running sums, 2000
deterministic pixels, :func:`ese_toolkit.gates.precision` docs in
``docs/ci.md``): at ``S = 4096`` a median of 2.5e-5 and a maximum of 6.0e-5,
at ``S = 32000`` 2.0e-4 and 4.8e-4, about ``S u / 4``; noisy pixels stay near
``sqrt(S) u / 3``. The renders agree with each other to 1e-10 on such pixels,
so a t-test reads the reference's last bits as a bias.

So every test of :func:`~ese_toolkit.gates.check` shrinks the difference
``d = mean - reference`` by a tolerance ``tol = precision * |reference|``
before dividing by its standard error (:func:`shrink_difference`): an
element whose ``|d| <= tol`` is not significant, whatever its variance. The
default ``precision`` (:func:`accumulation_precision`) is the worst-case
bound ``(S + 1) u`` for a float32 reference of known ``S`` (from
``reference_spp``, or its header or sidecar, :mod:`ese_toolkit.io.metadata`),
plus the storage roundoff ``2^-11`` of a half-float file; with ``S`` unknown
it assumes :data:`UNKNOWN_SPP` samples (``9.8e-4``); a float64 file or array
is exact (``0``).

References
----------
.. [1] N. J. Higham. Accuracy and Stability of Numerical Algorithms, 2nd ed.,
   SIAM 2002, ch. 4 (summation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "U32",
    "U16",
    "UNKNOWN_SPP",
    "ReferenceInfo",
    "accumulation_precision",
    "reference_info",
    "resolve_precision",
    "shrink_difference",
]

#: Unit roundoff of float32 (``eps32 / 2``).
U32 = 2.0**-24
#: Unit roundoff of half floats (storage of a half-float EXR).
U16 = 2.0**-11
#: Samples per pixel assumed for a float32 or half reference whose spp is unknown.
UNKNOWN_SPP = 16384


@dataclass(frozen=True)
class ReferenceInfo:
    """What is known about how the reference was stored and made.

    ``dtype`` is ``"half"``, ``"float"`` (float32), ``"double"`` (float64 or
    exact) or ``""`` (unknown: treated as float); ``spp`` its samples per
    pixel (``None`` when unknown) and ``spp_source`` where that came from;
    ``digest`` the :func:`ese_toolkit.independence.pixel_digest` of its decoded
    planes (``None`` for reference runs); ``path`` the file (``None`` for arrays).
    """

    dtype: str = ""
    spp: float | None = None
    spp_source: str = ""
    digest: str | None = None
    path: str | None = None


def accumulation_precision(dtype: str, spp: float | None) -> float:
    """The default relative tolerance of a reference stored as ``dtype`` that averages ``spp`` samples.

    Examples
    --------
    >>> accumulation_precision("double", 32000)
    0.0
    >>> f"{accumulation_precision('float', 32000):.3g}", f"{accumulation_precision('float', None):.3g}"
    ('0.00191', '0.000977')
    >>> f"{accumulation_precision('half', 1):.3g}"
    '0.000488'
    """
    if dtype in ("double", "uint", "exact"):
        return 0.0
    s = UNKNOWN_SPP if spp is None or not math.isfinite(spp) or spp < 1 else float(spp)
    out = (s + 1.0) * U32  # (S - 1) additions, the division by S, the float32 store
    return out + U16 if "half" in dtype else out


def resolve_precision(info: ReferenceInfo, *, reference_precision: float | None, reference_spp: float | None) -> tuple[float, str]:
    """The precision a run uses and how it was chosen (one phrase for the messages)."""
    if reference_precision is not None:
        p = float(reference_precision)
        if not (math.isfinite(p) and 0.0 <= p < 1.0):
            raise InputError(f"reference_precision must be a relative tolerance in [0, 1); got {reference_precision!r}")
        return p, "given"
    spp = reference_spp if reference_spp is not None else info.spp
    p = accumulation_precision(info.dtype, spp)
    if p == 0.0:
        return 0.0, "exact (a float64 reference)"
    kind = {"half": "half", "float": "float32"}.get(info.dtype, info.dtype or "float32 (assumed)")
    if spp is None:
        return p, f"{kind} reference of unknown spp (assumed {UNKNOWN_SPP}): (S + 1) u32"
    src = "given" if reference_spp is not None else info.spp_source
    return p, f"{kind} reference at {spp:g} spp ({src}): (S + 1) u32" + (" + u16" if info.dtype == "half" else "")


def shrink_difference(d: np.ndarray, tol: np.ndarray | float | None) -> np.ndarray:
    """``sign(d) * max(|d| - tol, 0)``: the part of a difference beyond the reference's precision.

    Examples
    --------
    >>> shrink_difference(np.array([-3.0, 0.5, 2.0]), 1.0).tolist()
    [-2.0, 0.0, 1.0]
    """
    d = np.asarray(d, dtype=np.float64)
    if tol is None:
        return d
    return np.sign(d) * np.maximum(np.abs(d) - tol, 0.0)


def _dtype_of_array(x: Any) -> str:
    dt = np.asarray(x).dtype
    if dt == np.float16:
        return "half"
    if dt == np.float32:
        return "float"
    return "double"


def reference_info(reference: Any, *, layer: str | None = None, channels: Any = None, runs: bool = False) -> ReferenceInfo:
    """How the reference (a file, an array, or with ``runs`` a set of reference runs) was stored, its spp and digest.

    A file is decoded once more (one image) for its pixel type and digest;
    its spp comes from its sidecar or header (:func:`ese_toolkit.io.metadata.render_metadata`).
    For runs, the first run file stands for all (each run's own precision
    applies: the runs' mean averages their rounding errors only when they differ).
    """
    from ..io.discovery import is_pathlike

    if reference is None:
        return ReferenceInfo()
    if runs:
        if isinstance(reference, np.ndarray) or (isinstance(reference, (list, tuple)) and reference and not is_pathlike(reference[0])):
            return ReferenceInfo(_dtype_of_array(reference if isinstance(reference, np.ndarray) else reference[0]))
        first = _first_run(reference)
        if first is None:
            return ReferenceInfo(dtype="double")
        one = reference_info(first, layer=layer, channels=channels)
        return ReferenceInfo(one.dtype, one.spp, one.spp_source and f"{one.spp_source} of {first.name}", None, str(reference))
    if not is_pathlike(reference):
        if isinstance(reference, (list, tuple)) and reference and not is_pathlike(reference[0]):
            return ReferenceInfo(_dtype_of_array(reference[0]))
        from ..independence import pixel_digest

        a = np.asarray(reference)
        return ReferenceInfo(_dtype_of_array(a), digest=pixel_digest(a) if a.ndim in (2, 3) else None)
    return _file_info(reference, layer=layer, channels=channels)


def _file_info(path: Any, *, layer, channels) -> ReferenceInfo:
    from pathlib import Path

    from ..independence import pixel_digest
    from ..io import read_header, read_image
    from ..io.metadata import render_metadata

    p = Path(str(path))
    try:
        img = read_image(p, layer=layer, channels=channels)
        header = read_header(p)
    except Exception:  # the reference's reader reports unreadable files with the reason
        return ReferenceInfo(path=str(p))
    kinds = set(img.pixel_type.split("+")) if img.pixel_type else {str(img.planes[0].dtype)}
    dtype = "half" if "half" in kinds else "float" if kinds & {"float", "float32"} else "double" if kinds & {"float64", "uint"} else "float"
    meta = render_metadata(p, header, layer=layer)
    return ReferenceInfo(dtype, None if meta.spp is None else float(meta.spp), meta.source, pixel_digest(img.planes), str(p))


def _first_run(runs: Any):
    from ..analysis.read import items_and_reference

    try:
        items, _, _ = items_and_reference(runs, None)
    except InputError:
        return None
    return items[0].path if items and items[0].path is not None else None
