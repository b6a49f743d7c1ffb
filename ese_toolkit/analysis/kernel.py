"""The per-render kernel: from one render's pixels to its error image and spectrum terms.

Everything here works on one render at a time and returns arrays; the chunk
reduction (:mod:`.reduce`) folds the results into accumulators.

- :func:`scalar_image`: the scalar channel(s) of a render (luminance
  ``Y = 0.212671 R + 0.715160 G + 0.072169 B`` or RGB), in float64;
- :func:`error_terms`: the error image ``e`` (absolute or relative), its
  half power spectrum and radial average (:func:`ese_toolkit.spectra.streaming_terms`);
- :func:`pixel_digest`: a hash of the decoded pixels (xxh3-128 when
  ``xxhash`` is installed, else BLAKE2b-128), to spot duplicated renders;
- :func:`shifted_add`: the per-sample update of the shifted-data moments.

Luminance-minus-reference and the moment update run in a small C extension
(``_kernels.c``) that fuses numpy's passes over memory into one; it performs
the same floating-point operations in the same order, so its results equal
the numpy fallbacks here bit for bit (``tests/test_kernel.py``).

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations


import numpy as np

from ..color import LUMINANCE, RELATIVE_FORMS, to_scalar
from ..independence import DIGEST_METHOD, pixel_digest  # one digest for the analysis and the gates
from ..spectra import streaming_terms

__all__ = ["scalar_image", "luminance_error", "error_terms", "shifted_add", "pixel_digest", "DIGEST_METHOD", "FUSED"]

try:
    from . import _kernels
except ImportError:  # pragma: no cover - built with the package
    _kernels = None

#: Whether the fused C kernels are in use (else the numpy fallbacks, same bits).
FUSED = _kernels is not None



def scalar_image(px: np.ndarray, color: str) -> np.ndarray:
    """The ``H x W x c`` float64 scalar image of ``px`` (:func:`ese_toolkit.color.to_scalar`).

    Luminance is summed channel by channel into one float64 image, without a
    float64 copy of all channels.

    Examples
    --------
    >>> scalar_image(np.ones((2, 2, 3), np.float32), "luminance")[..., 0]
    array([[1., 1.],
           [1., 1.]])
    """
    if color == "luminance" and px.ndim == 3 and px.shape[-1] >= 3:
        y = np.multiply(px[..., 0], LUMINANCE[0], dtype=np.float64)
        y += np.multiply(px[..., 1], LUMINANCE[1], dtype=np.float64)
        y += np.multiply(px[..., 2], LUMINANCE[2], dtype=np.float64)
        return y[..., None]
    return to_scalar(px, color)


def luminance_error(px: np.ndarray, ref_scalar: np.ndarray, *, fused: bool | None = None) -> np.ndarray:
    """``Y(px) - ref_scalar`` as an ``H x W x 1`` float64 image (``Y``: :func:`scalar_image`).

    ``fused``: use the C kernel (default: when built); the result is the same.

    Examples
    --------
    >>> px = np.ones((2, 3, 3), np.float32); ref = np.zeros((2, 3, 1))
    >>> bool(np.array_equal(luminance_error(px, ref, fused=False), luminance_error(px, ref)))
    True
    """
    use_c = FUSED if fused is None else fused and FUSED
    ok = px.ndim == 3 and px.shape[-1] >= 3 and px.dtype in (np.float32, np.float64) and ref_scalar.dtype == np.float64
    if not (use_c and ok):
        y = scalar_image(px, "luminance")
        return np.subtract(y, ref_scalar, out=None if np.shares_memory(y, px) else y)
    x = np.ascontiguousarray(px)
    ref = np.ascontiguousarray(ref_scalar)
    out = np.empty(px.shape[:2] + (1,), dtype=np.float64)
    if ref.size != out.size:
        raise ValueError(f"reference of {ref.size} values for an image of {out.size} pixels")
    _kernels.luma_error(out, x, ref, x.itemsize, x.shape[-1], *LUMINANCE)
    return out


def shifted_add(x: np.ndarray, k: np.ndarray, s: np.ndarray, q: np.ndarray, tmp: np.ndarray, *, fused: bool | None = None) -> None:
    """``d = x - k; s += d; q += d^2`` in place (float64 ``k, s, q, tmp``; ``tmp`` is scratch).

    The shifted-data update of :class:`ese_toolkit.analysis.reduce.Shifted`.

    Examples
    --------
    >>> k = np.zeros(3); s = np.zeros(3); q = np.zeros(3)
    >>> shifted_add(np.array([1.0, 2.0, 3.0]), k, s, q, np.empty(3)); q.tolist()
    [1.0, 4.0, 9.0]
    """
    use_c = FUSED if fused is None else fused and FUSED
    if use_c and x.dtype in (np.float32, np.float64) and x.flags.c_contiguous and x.size == k.size:
        _kernels.shifted_add(x, k, s, q, x.itemsize)
        return
    np.subtract(x, k, out=tmp)
    s += tmp
    np.multiply(tmp, tmp, out=tmp)
    q += tmp


def error_terms(
    px: np.ndarray,
    ref_scalar: np.ndarray,
    *,
    color: str,
    relative: str | None,
    convention: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(e, P, radial)`` of one render: its error image, power to accumulate, radial average.

    ``e = scalar(render) - scalar(reference)`` (or the relative form named by
    ``relative``, a key of :data:`ese_toolkit.color.RELATIVE_FORMS`); ``P``
    and ``radial`` as :func:`ese_toolkit.spectra.streaming_terms` defines them.
    """
    if color == "luminance":
        e = luminance_error(px, ref_scalar)
    else:
        e = scalar_image(px, color) - ref_scalar
    if relative:
        e = RELATIVE_FORMS[relative][1](e, ref_scalar)
    p, radial = streaming_terms(e, convention)
    return e, p, radial
