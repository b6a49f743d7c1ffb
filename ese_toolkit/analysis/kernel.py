"""The per-render kernel: from one render's pixels to its error image and spectrum terms.

Everything here works on one render at a time and returns arrays; the chunk
reduction (:mod:`.reduce`) folds the results into accumulators.

- :func:`scalar_planes`: the one scalar image of a render or a reference
  (luminance ``Y = (0.212671 R + 0.715160 G) + 0.072169 B`` or RGB, float64),
  from its planes; :func:`scalar_image` from interleaved pixels (the same
  operations);
- :func:`error_terms`: the error image ``e`` (absolute or relative), its
  half power spectrum and radial average (:func:`ese_toolkit.spectra.streaming_terms`);
- :func:`pixel_digest`: a hash of the decoded pixels (xxh3-128 when
  ``xxhash`` is installed, else BLAKE2b-128), to spot duplicated renders;
- :func:`shifted_add`, :func:`shifted_moments`, :func:`merge_into`,
  :func:`gates_level`: the stream's one moments algorithm (:mod:`ese_toolkit.moments`;
  the wrappers live in :mod:`.moments_kernel`, re-exported here): the
  per-sample update of the shifted-data sums (with the third power for the
  bias gate), their moments, Chan's (and Pébay's) merge;
- on the separate channel planes OpenEXR decodes (no interleaving):
  :func:`all_finite`, :func:`pixels_update` (the renders' moments) and
  :func:`luminance_update` (error image, its moments, MSE and the pair
  difference, in one pass); :func:`power_update` (power spectrum sum and
  radial average).

Luminance-minus-reference and the moment update run in a small C extension
(``_kernels.c``) that fuses numpy's passes over memory into one; it performs
the same floating-point operations in the same order, so its results equal
the numpy fallbacks here bit for bit (``tests/test_kernel.py``); the two
sums that :func:`luminance_update` returns are summed by rows in C and by
numpy's pairwise rule in the fallback (equal to rounding).

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..color import COLOR_MODES, LUMINANCE, RELATIVE_FORMS, weighted_sum
from ..independence import DIGEST_METHOD, pixel_digest  # one digest for the analysis and the gates
from ..spectra import CONVENTIONS, half_annuli, streaming_terms
from .moments_kernel import block_sums2, gates_level, merge_into, shifted_add, shifted_moments, shifted_step  # the moments algorithm, re-exported

__all__ = [
    "scalar_planes",
    "scalar_image",
    "luminance_error",
    "error_terms",
    "shifted_add",
    "all_finite",
    "pixels_update",
    "luminance",
    "luminance_update",
    "power_update",
    "merge_into",
    "shifted_moments",
    "block_sums2",
    "gates_level",
    "pixel_digest",
    "DIGEST_METHOD",
    "FUSED",
]

try:
    from . import _kernels
except ImportError:  # pragma: no cover - built with the package
    _kernels = None

#: Whether the fused C kernels are in use (else the numpy fallbacks, same bits).
FUSED = _kernels is not None



def scalar_planes(planes: Sequence[np.ndarray], color: str) -> np.ndarray:
    """The one scalar image of a render or a reference: its ``H x W`` channel planes in the colour mode, float64 ``H x W x c``.

    A mode with weights (``"luminance"``: :data:`ese_toolkit.color.LUMINANCE`)
    gives ``c = 1``, ``(w0 x0 + w1 x1) + w2 x2`` of the first planes
    (:func:`luminance`, one C pass on contiguous float32/float64 planes, the
    same operations in numpy otherwise), or the only plane; a mode without
    (``"rgb"``) keeps every plane (``c = C``). The renders of every pass
    (:func:`luminance_update` performs the same operations) and the gates'
    reference go through it.

    Raises
    ------
    ValueError
        A weighted mode given fewer planes than weights (but more than one).

    Examples
    --------
    >>> scalar_planes((np.ones((1, 2), np.float32),) * 3, "luminance").shape
    (1, 2, 1)
    >>> scalar_planes((np.ones((1, 2)),) * 2, "rgb").shape
    (1, 2, 2)
    """
    w = COLOR_MODES[color].weights
    if w is None:
        return np.stack([np.asarray(p, dtype=np.float64) for p in planes], axis=-1)
    if len(planes) != 1 and len(planes) < len(w):
        raise ValueError(f"{color} needs 1 or >= {len(w)} channels; got {len(planes)}")
    return luminance(tuple(planes[: len(w)]), weights=w)[:, :, None]


def scalar_image(px: np.ndarray, color: str) -> np.ndarray:
    """The ``H x W x c`` float64 scalar image of interleaved pixels ``px`` (``H x W x C``, or ``H x W``): :func:`scalar_planes` of its channels.

    Luminance is summed channel by channel into one float64 image, without a
    float64 copy of all channels.

    Examples
    --------
    >>> scalar_image(np.ones((2, 2, 3), np.float32), "luminance")[..., 0]
    array([[1., 1.],
           [1., 1.]])
    """
    return scalar_planes(_planes_of(px), color)


def _planes_of(px: np.ndarray) -> tuple[np.ndarray, ...]:
    """The channel planes of interleaved pixels (``H x W x C``; ``H x W``: one plane), as views."""
    x = np.asarray(px)
    return (x,) if x.ndim == 2 else tuple(x[..., c] for c in range(x.shape[-1]))


def luminance_error(px: np.ndarray, ref_scalar: np.ndarray, *, weights: np.ndarray | None = None, fused: bool | None = None) -> np.ndarray:
    """``Y(px) - ref_scalar`` as an ``H x W x 1`` float64 image (``Y``: :func:`scalar_image`; ``weights``: default :data:`~ese_toolkit.color.LUMINANCE`).

    ``fused``: use the C kernel (default: when built); the result is the same.

    Examples
    --------
    >>> px = np.ones((2, 3, 3), np.float32); ref = np.zeros((2, 3, 1))
    >>> bool(np.array_equal(luminance_error(px, ref, fused=False), luminance_error(px, ref)))
    True
    """
    ok = px.ndim == 3 and px.shape[-1] >= 3 and px.dtype in (np.float32, np.float64) and ref_scalar.dtype == np.float64
    w = LUMINANCE if weights is None else weights
    if not (_use_c(fused) and ok):
        planes = _planes_of(px)
        if len(planes) == 2:
            raise ValueError("luminance needs 1 or >= 3 channels; got 2")
        y = luminance(planes[:3], weights=w)[..., None]
        return np.subtract(y, ref_scalar, out=y)
    x = np.ascontiguousarray(px)
    ref = np.ascontiguousarray(ref_scalar)
    out = np.empty(px.shape[:2] + (1,), dtype=np.float64)
    if ref.size != out.size:
        raise ValueError(f"reference of {ref.size} values for an image of {out.size} pixels")
    _kernels.luma_error(out, x, ref, x.itemsize, x.shape[-1], *(float(v) for v in w))
    return out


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
    w = COLOR_MODES[color].weights
    if w is not None:
        e = luminance_error(px, ref_scalar, weights=w)
    else:
        e = scalar_image(px, color) - ref_scalar
    if relative:
        e = RELATIVE_FORMS[relative][1](e, ref_scalar)
    p, radial = streaming_terms(e, convention)
    return e, p, radial


def _use_c(fused: bool | None) -> bool:
    return FUSED if fused is None else bool(fused) and FUSED


def _itemsize(planes: tuple[np.ndarray, ...]) -> int | None:
    """4 or 8 when every plane is a C-contiguous float32 / float64 array of one dtype, else ``None``."""
    dt = planes[0].dtype
    if dt not in (np.float32, np.float64) or any(p.dtype != dt or not p.flags.c_contiguous for p in planes):
        return None
    return dt.itemsize


def all_finite(planes: tuple[np.ndarray, ...], *, fused: bool | None = None) -> bool:
    """Whether no value of any plane is NaN or infinite.

    Examples
    --------
    >>> all_finite((np.ones((2, 2), np.float32), np.array([[1.0, np.inf], [0, 0]], np.float32)))
    False
    """
    size = _itemsize(planes)
    if _use_c(fused) and size is not None:
        return bool(_kernels.all_finite(tuple(planes), size))
    return all(bool(np.isfinite(p).all()) for p in planes)


def pixels_update(planes: tuple[np.ndarray, ...], k: np.ndarray, s: np.ndarray, q: np.ndarray, *, first: bool, fused: bool | None = None) -> None:
    """Shifted-data moments of the planes into interleaved ``H x W x C`` float64 ``k, s, q``, in place.

    ``first``: ``k = x, s = q = 0``; else ``d = x - k; s += d; q += d^2``
    (:class:`ese_toolkit.analysis.reduce.Shifted`).

    Examples
    --------
    >>> k, s, q = (np.empty((1, 2, 2)) for _ in range(3))
    >>> pl = (np.array([[1.0, 2.0]]), np.array([[3.0, 4.0]]))
    >>> pixels_update(pl, k, s, q, first=True); pixels_update(pl, k, s, q, first=False); q.tolist()
    [[[0.0, 0.0], [0.0, 0.0]]]
    """
    size = _itemsize(planes)
    if _use_c(fused) and size is not None:
        _kernels.pixels_update(tuple(planes), size, k, s, q, bool(first))
        return
    shifted_step(np.stack([np.asarray(p, dtype=np.float64) for p in planes], axis=-1), k, s, q, first)


def luminance(planes: tuple[np.ndarray, ...], *, weights: np.ndarray | None = None, fused: bool | None = None) -> np.ndarray:
    """``Y = (0.212671 x0 + 0.715160 x1) + 0.072169 x2`` of the first three planes, or the only plane, as float64 ``H x W``.

    ``weights``: other weights for the three planes (default
    :data:`ese_toolkit.color.LUMINANCE`). The same operations in the same
    order as :func:`scalar_planes` and the C kernels.

    Examples
    --------
    >>> luminance((np.ones((1, 2), np.float32),) * 3).tolist()
    [[1.0, 1.0]]
    """
    w = LUMINANCE if weights is None else weights
    if len(planes) == 1:
        return np.array(planes[0], dtype=np.float64)
    if len(planes) < 3 or len(w) != 3:
        raise ValueError(f"luminance needs 3 planes (R, G, B) or one, and 3 weights; got {len(planes)} planes")
    size = _itemsize(tuple(planes))
    if _use_c(fused) and size is not None:
        y = np.empty(planes[0].shape)
        _kernels.luma_planes(tuple(planes), size, y, *(float(v) for v in w))
        return y
    return weighted_sum(planes[:3], w)


def luminance_update(
    planes: tuple[np.ndarray, ...],
    ref_scalar: np.ndarray,
    out: np.ndarray,
    prev: np.ndarray | None,
    error: tuple[np.ndarray, np.ndarray, np.ndarray],
    error_first: bool,
    pixels: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    pixels_first: bool,
    *,
    weights: np.ndarray | None = None,
    fused: bool | None = None,
) -> tuple[float, float]:
    """One render in luminance mode: ``out = Y - ref``, its moments, the pixel moments; ``(sum e^2, sum (prev - e)^2)``.

    ``Y`` is :func:`luminance` of the planes (``weights``: default
    :data:`~ese_toolkit.color.LUMINANCE`); ``error`` and ``pixels`` are the ``(k, s,
    q)`` of the shifted-data moments (:func:`pixels_update`), ``pixels``
    ``None`` to skip them; ``prev``: the previous render's ``out`` (or
    ``None``, then the second sum is 0). One pass over memory in C.

    Examples
    --------
    >>> pl = tuple(np.full((2, 2), 2.0, np.float32) for _ in range(3))
    >>> out, ek, es, eq = (np.empty((2, 2, 1)) for _ in range(4))
    >>> e2, d2 = luminance_update(pl, np.ones((2, 2, 1)), out, None, (ek, es, eq), True, None, False)
    >>> round(e2, 9), d2
    (4.0, 0.0)
    """
    w = LUMINANCE if weights is None else weights
    size = _itemsize(planes)
    ok = size is not None and len(planes) != 2 and ref_scalar.dtype == np.float64 and ref_scalar.flags.c_contiguous
    if _use_c(fused) and ok:
        pk, ps, pq = pixels if pixels is not None else (None, None, None)
        return _kernels.render_update(
            tuple(planes), size, planes[0].shape[1], ref_scalar, *(float(v) for v in w), out, prev, *error, bool(error_first),
            pk, ps, pq, bool(pixels_first),
        )
    np.subtract(luminance(planes, weights=w)[:, :, None], ref_scalar, out=out)
    sum_e2 = float(np.square(out).sum(axis=1).sum())
    sum_d2 = 0.0 if prev is None else float(np.square(prev - out).sum(axis=1).sum())
    shifted_step(out, *error, error_first)
    if pixels is not None:
        pixels_update(planes, *pixels, first=pixels_first, fused=False)
    return sum_e2, sum_d2


def power_update(e: np.ndarray, acc: np.ndarray | None, *, convention: str, fused: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Add one error image's spectrum to ``acc`` (``None``: start it); ``(acc, radial average)``.

    What :func:`ese_toolkit.spectra.streaming_terms` computes, accumulated in
    place. For one channel in an ``annular`` convention (``normalized``): a real FFT along
    rows and a complex one along columns (numpy's pocketfft, one thread),
    then ``|F|^2 / (H W)``, its sum and its radial binning in one C pass.

    Examples
    --------
    >>> e = np.random.default_rng(0).normal(size=(8, 6, 1))
    >>> acc, radial = power_update(e, None, convention="normalized")
    >>> p, r = streaming_terms(e, "normalized")
    >>> bool(np.allclose(acc, p) and np.allclose(radial, r))
    True
    """
    if not (_use_c(fused) and CONVENTIONS[convention].annular and e.ndim == 3 and e.shape[2] == 1):
        p, radial = streaming_terms(e, convention)
        if acc is None:
            return np.array(p, dtype=np.float64), radial
        acc += p
        return acc, radial
    h, w = e.shape[:2]
    f = np.fft.rfft(e[:, :, 0], axis=1)
    f = np.fft.fft(f, axis=0, out=f)
    labels, wts, counts = half_annuli(h, w)
    first = acc is None
    if first:
        acc = np.empty(f.shape)
    sums = np.zeros(counts.size)
    _kernels.power_update(f, float(h * w), acc, first, labels, wts, sums)
    return acc, sums / counts
