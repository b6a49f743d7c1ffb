"""Fourier power spectra of error images and their radial averages.

Two conventions, chosen by name from :data:`CONVENTIONS`; every output says
which it used.

``"normalized"`` (the default)
    ``P = |fft2(e)|^2 / (H W)`` over the whole image, no crop. By Parseval
    its mean over all frequencies equals the MSE, so white noise of variance
    sigma^2 lies flat at sigma^2 at any resolution or aspect ratio. The radial
    average bins every DFT bin by ``rho = sqrt(fx^2 + fy^2)`` (cycles per
    pixel, ``fx, fy`` as from ``fftfreq``) into annuli of width
    ``1 / min(H, W)`` centred at ``k / min(H, W)``, from 0 up to the corner
    (``sqrt(0.5)``); empty annuli are dropped.

``"paper"``
    Reproduces the paper's numbers [1]_: crop to the central ``s x s`` square
    (``s = min(H, W)``), ``P = |fftshift(fft2(e))|^2`` with no window, mean
    removal or normalisation, then a polar resampling centred on the DC bin
    (index ``s // 2``): radii ``r = 0 .. floor((s - 1) / 2)``, ``4 s`` angles
    over ``[0, 2 pi)``, bilinear interpolation clamped at the border, averaged
    over the angles. Frequencies are reported as ``r / s`` cycles per pixel.
    The analysis computes the same average per render from the half
    spectrum ``|rfft2|^2`` with one precomputed sparse operator
    (:func:`streaming_terms`) and rebuilds the shifted square once.

For ``H x W x c`` error images (RGB mode) the power is averaged over channels.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._validate import check_choice

__all__ = [
    "FREQUENCY_RANGES",
    "CONVENTIONS",
    "Convention",
    "convention_of",
    "power_spectrum",
    "radial_average",
    "radial_frequencies",
    "radial_spectrum",
    "streaming_terms",
    "full_from_streaming",
    "half_annuli",
]


#: Frequency range name -> (lo, hi) in cycles per pixel: thirds of the Nyquist
#: range 0..0.5; ``high`` includes the diagonal corner frequencies above 0.5.
#: The CI gates compare the ensemble bands in these ranges and the convergence
#: rates are fitted per range.
FREQUENCY_RANGES: dict[str, tuple[float, float]] = {
    "low": (0.0, 1.0 / 6.0),
    "mid": (1.0 / 6.0, 1.0 / 3.0),
    "high": (1.0 / 3.0, math.inf),
}


def _as_stack(e: np.ndarray) -> np.ndarray:
    a = np.asarray(e, dtype=np.float64)
    if a.ndim == 2:
        return a[:, :, None]
    if a.ndim != 3:
        raise ValueError(f"error image must be H x W or H x W x c; got shape {a.shape}")
    return a


def _half_power(e: np.ndarray) -> np.ndarray:
    """``|rfft2(e)|^2`` averaged over channels: the ``H x (W//2+1)`` half, unnormalised.

    numpy's pocketfft, a real FFT along rows then a complex one along
    columns in place (what ``rfft2`` computes, without its copies; and no
    scipy import in the workers).
    """
    f = np.fft.rfft(e, axis=1)
    f = np.fft.fft(f, axis=0, out=f)
    if e.shape[2] == 1:
        p = np.square(f.real[:, :, 0])
        p += np.square(f.imag[:, :, 0])
        return p
    return np.mean(np.square(f.real) + np.square(f.imag), axis=2)


def _fft_power(e: np.ndarray) -> np.ndarray:
    return _full_from_rfft(_half_power(e), e.shape[1])


def _full_from_rfft(half: np.ndarray, w: int) -> np.ndarray:
    """Rebuild the full ``H x W`` power from the ``H x (W//2+1)`` half (Hermitian symmetry)."""
    h = half.shape[0]
    full = np.empty((h, w))
    k = half.shape[1]
    full[:, :k] = half
    if w > k:
        # P[y, x] = P[-y, -x] for x in k..w-1
        cols = np.arange(k, w)
        rows = (-np.arange(h)) % h
        full[:, cols] = half[rows][:, (w - cols) % w]
    return full


def _power_normalized(e: np.ndarray) -> np.ndarray:
    h, w = e.shape[:2]
    return _fft_power(e) / (h * w)


def _crop_square(e: np.ndarray) -> np.ndarray:
    h, w = e.shape[:2]
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    return e[y0 : y0 + s, x0 : x0 + s]


def _power_paper(e: np.ndarray) -> np.ndarray:
    sq = _crop_square(e)
    return np.fft.fftshift(_fft_power(sq))


@lru_cache(maxsize=16)
def _annuli(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    rho = np.sqrt(fx * fx + fy * fy)
    step = 1.0 / min(h, w)
    k = np.rint(rho / step).astype(np.int64).ravel()
    counts = np.bincount(k)
    used = np.flatnonzero(counts)
    remap = np.full(counts.size, -1)
    remap[used] = np.arange(used.size)
    labels = remap[k]
    freqs = used * step
    return labels, counts[used].astype(np.float64), freqs


@lru_cache(maxsize=8)
def half_annuli(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Annulus labels and Hermitian weights of the ``H x (W//2+1)`` half spectrum.

    Column ``c`` of the half stands for itself and, for ``1 <= c <= W - W//2 - 1``,
    for its mirror ``(-y, W - c)``, which lies in the same annulus: weight 2.
    """
    labels, counts, _ = _annuli(h, w)
    k = w // 2 + 1
    half = np.ascontiguousarray(labels.reshape(h, w)[:, :k]).ravel()
    wts = np.ones(k)
    wts[1 : w - k + 1] = 2.0
    return half, np.broadcast_to(wts, (h, k)).ravel().copy(), counts


def streaming_terms(e: np.ndarray, convention: str) -> tuple[np.ndarray, np.ndarray]:
    """``(P to accumulate, radial average)`` of one ``H x W x c`` error image, for the pipeline.

    ``P`` is always a half spectrum, ``|rfft2|^2`` averaged over channels
    (``H x (W//2+1)``); rebuild the full mean spectrum once from the
    accumulated ``P`` with :func:`full_from_streaming`. The radial average
    equals :func:`radial_average` of :func:`power_spectrum` up to rounding.

    ``normalized``: ``P`` is the half of ``|fft2(e)|^2/(HW)``; the radial
    average bins the half with Hermitian weights.

    ``paper``: ``P`` is the unnormalised half of the central ``s x s``
    square. The paper's polar resampling [1]_ is linear in the power, so it
    is applied as one sparse operator on the half, precomputed once per
    ``s`` (each bilinear tap moved to its bin of the half by the
    ``fftshift`` index map and the Hermitian symmetry
    ``P[y, x] = P[-y, -x]``, duplicate taps summed), instead of building,
    shifting and resampling the full spectrum per render.

    References
    ----------
    .. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the
       Error of Light Transport Algorithms. CGF 38(4), EGSR 2019.

    Examples
    --------
    >>> e = np.random.default_rng(0).normal(size=(9, 12))
    >>> half, radial = streaming_terms(e, "paper")
    >>> half.shape, radial.shape
    ((9, 5), (5,))
    >>> full = power_spectrum(e, convention="paper")
    >>> bool(np.allclose(radial, radial_average(full, convention="paper"), rtol=1e-12))
    True
    >>> bool(np.allclose(full_from_streaming(half, 12, "paper"), full, rtol=1e-12))
    True
    """
    check_choice("convention", convention, CONVENTIONS)
    return CONVENTIONS[convention].stream(_as_stack(e))


def _stream_normalized(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`streaming_terms` of ``normalized``: the half of ``|fft2(e)|^2/(HW)`` and its Hermitian-weighted annular average."""
    h, w = e.shape[:2]
    p = _half_power(e)
    p /= h * w
    labels, wts, counts = half_annuli(h, w)
    return p, np.bincount(labels, weights=p.ravel() * wts, minlength=counts.size) / counts


def _stream_paper(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`streaming_terms` of ``paper``: the unnormalised half of the central square and the polar average applied to it."""
    p = _half_power(_crop_square(e))
    return p, _radial_paper_half(p)


def full_from_streaming(p: np.ndarray, width: int, convention: str) -> np.ndarray:
    """The full spectrum, as :func:`power_spectrum` lays it out, from an accumulated :func:`streaming_terms` ``P``.

    ``width`` is the error image's width; the ``paper`` convention ignores it
    (its square side is ``P.shape[0]``) and returns the fftshifted square.
    """
    check_choice("convention", convention, CONVENTIONS)
    return CONVENTIONS[convention].rebuild(np.asarray(p, dtype=np.float64), int(width))


def _rebuild_normalized(p: np.ndarray, width: int) -> np.ndarray:
    if p.ndim != 2 or p.shape[1] != width // 2 + 1:
        raise ValueError(f"expected an H x (width//2+1) = H x {width // 2 + 1} half spectrum; got shape {p.shape}")
    return _full_from_rfft(p, width)


def _rebuild_paper(p: np.ndarray, width: int) -> np.ndarray:
    if p.ndim != 2 or p.shape[1] != p.shape[0] // 2 + 1:
        raise ValueError(f"the paper convention accumulates an s x (s//2+1) half spectrum; got shape {p.shape}")
    return np.fft.fftshift(_full_from_rfft(p, p.shape[0]))


def _radial_normalized(p: np.ndarray) -> np.ndarray:
    labels, counts, _ = _annuli(*p.shape)
    return np.bincount(labels, weights=p.ravel(), minlength=counts.size) / counts


def _polar_taps(s: int, radii: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(tx, ty, x0, x1, y0, y1)`` of the paper's polar grid at ``radii`` (rows) and ``4 s`` angles (columns).

    Sample ``(r, a)`` lies at ``(c + r sin a, c + r cos a)`` about the DC bin
    ``c = s // 2`` of the fftshifted square, clamped to ``[0, s - 1]``; its
    bilinear taps are ``(y0|y1, x0|x1)`` with fractions ``ty, tx``.
    """
    c = s // 2
    theta = np.arange(4 * s) * (2 * np.pi / (4 * s))
    x = np.clip(c + radii[:, None] * np.cos(theta)[None, :], 0, s - 1)
    y = np.clip(c + radii[:, None] * np.sin(theta)[None, :], 0, s - 1)
    x0 = np.clip(np.floor(x).astype(np.int64), 0, s - 2 if s > 1 else 0)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, s - 2 if s > 1 else 0)
    x1 = np.minimum(x0 + 1, s - 1)
    y1 = np.minimum(y0 + 1, s - 1)
    return x - x0, y - y0, x0, x1, y0, y1


@lru_cache(maxsize=4)
def _polar_weights(s: int) -> tuple[np.ndarray, ...]:
    return _polar_taps(s, np.arange((s - 1) // 2 + 1, dtype=np.float64))


def _radial_paper(p: np.ndarray) -> np.ndarray:
    """The paper's polar average of a full fftshifted ``s x s`` spectrum (the one-shot path)."""
    s = p.shape[0]
    if p.shape[1] != s:
        raise ValueError(f"the paper convention needs a square spectrum; got {p.shape}")
    tx, ty, x0, x1, y0, y1 = _polar_weights(s)
    v = (
        p[y0, x0] * (1 - tx) * (1 - ty)
        + p[y0, x1] * tx * (1 - ty)
        + p[y1, x0] * (1 - tx) * ty
        + p[y1, x1] * tx * ty
    )
    return v.mean(axis=1)


def _half_fold(s: int) -> np.ndarray:
    """``s x s``: the flat index in the ``s x (s//2+1)`` half spectrum of each fftshifted position.

    Shifted ``(y, x)`` is unshifted ``(u, v) = ((y - c) mod s, (x - c) mod s)``;
    a ``v`` past the half's last column ``s // 2`` is read at its Hermitian
    mirror ``((-u) mod s, s - v)``, whose power is equal for a real image.
    """
    k = s // 2 + 1
    u = (np.arange(s) - s // 2) % s
    mirror = u >= k
    return np.where(mirror[None, :], ((-u) % s)[:, None] * k + (s - u)[None, :], u[:, None] * k + u[None, :])


#: Polar taps per block when building the operator: bounds its memory and keeps
#: the temporaries in cache (first build at s = 512: ~0.1 s of CPU, once per process).
_TAPS_PER_BLOCK = 1 << 16


@lru_cache(maxsize=8)
def _paper_half_operator(s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's polar average as a sparse operator on the ``s x (s//2+1)`` half power.

    The bilinear polar resampling and the mean over ``4 s`` angles are linear
    in ``P``: ``radial[r] = sum_j w[j] * half.flat[bins[j]]`` over the ``j``
    of radius ``r``, a contiguous run starting at ``starts[r]``. Each of the
    four taps of every sample (:func:`_polar_taps`) is moved onto the half
    with :func:`_half_fold`; taps of one radius landing on the same bin are
    summed (in a fixed order: bins sorted, ties in tap order); ``w`` includes
    the ``1 / (4 s)`` of the mean over angles.

    Returns ``(bins, w, starts)``.
    """
    nr, ntap = (s - 1) // 2 + 1, 16 * s  # 4 taps of 4 s angles per radius
    fold = _half_fold(s).ravel() * ntap  # bin * ntap + tap: sorting it orders by bin, ties by tap
    step = max(1, _TAPS_PER_BLOCK // ntap)
    bins, wts, counts = [], [], []
    for r0 in range(0, nr, step):
        tx, ty, x0, x1, y0, y1 = _polar_taps(s, np.arange(r0, min(nr, r0 + step), dtype=np.float64))
        sx, sy = 1 - tx, 1 - ty
        y0, y1 = y0 * s, y1 * s
        key = np.concatenate([fold[y + x] for y, x in ((y0, x0), (y0, x1), (y1, x0), (y1, x1))], axis=1)
        key += np.arange(ntap)
        key.sort(axis=1)  # one radius per row
        tap = key % ntap
        key //= ntap
        w = np.take_along_axis(np.concatenate([sx * sy, tx * sy, sx * ty, tx * ty], axis=1), tap, axis=1)
        new = np.ones(key.shape, dtype=bool)
        new[:, 1:] = key[:, 1:] != key[:, :-1]
        first = np.flatnonzero(new)
        bins.append(key.ravel()[first])
        wts.append(np.add.reduceat(w.ravel(), first))
        counts.append(np.count_nonzero(new, axis=1))
    n = np.concatenate(counts)
    starts = np.concatenate([[0], np.cumsum(n[:-1])])
    return np.concatenate(bins).astype(np.intp), np.concatenate(wts) / (4 * s), starts  # intp: no conversion per render


def _radial_paper_half(half: np.ndarray) -> np.ndarray:
    """The paper's radial average from the ``s x (s//2+1)`` half power (the streaming path)."""
    bins, w, starts = _paper_half_operator(half.shape[0])
    return np.add.reduceat(np.take(np.ravel(half), bins) * w, starts)


def _freqs_normalized(h: int, w: int) -> np.ndarray:
    return _annuli(h, w)[2].copy()


def _freqs_paper(h: int, w: int) -> np.ndarray:
    s = min(h, w)
    return np.arange((s - 1) // 2 + 1) / s


@dataclass(frozen=True)
class Convention:
    """One spectrum convention: every step that depends on it, so a new convention is one :data:`CONVENTIONS` entry.

    ``power``, ``radial``, ``frequencies``: the one-shot spectrum of an
    ``H x W x c`` error, its radial average, the bins' cycles per pixel;
    ``stream`` (the analysis' per-render step, :func:`streaming_terms`) and
    ``rebuild`` (the merged half to the full spectrum once,
    :func:`full_from_streaming`); display: ``centred`` (the full spectrum is
    laid out DC-centred already), :meth:`display` / :meth:`stored` (to and
    from the DC-centred image ``spectrum.exr`` and the figures show),
    ``power_label`` (the figures' axis); ``annular``: ``stream`` is the
    Hermitian-weighted annular binning of the half ``|rfft2|^2 / (H W)``
    (:func:`half_annuli`), which the analysis' C kernel fuses
    (:func:`ese_toolkit.analysis.kernel.power_update`).
    """

    name: str
    description: str
    power: Callable[[np.ndarray], np.ndarray]
    radial: Callable[[np.ndarray], np.ndarray]
    frequencies: Callable[[int, int], np.ndarray]
    stream: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    rebuild: Callable[[np.ndarray, int], np.ndarray]
    centred: bool
    power_label: str
    annular: bool = False

    def display(self, p: np.ndarray) -> np.ndarray:
        """The full spectrum ``p`` (as :func:`power_spectrum` lays it out) DC-centred, for images and figures."""
        return p if self.centred else np.fft.fftshift(p)

    def stored(self, p: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`display`: a DC-centred spectrum (``spectrum.exr``) laid out as :func:`power_spectrum` does."""
        return p if self.centred else np.fft.ifftshift(p)


#: Convention name -> :class:`Convention`.
CONVENTIONS: dict[str, Convention] = {
    "normalized": Convention(
        "normalized",
        "P = |fft2(e)|^2 / (H W), whole image; radial average by annular binning (width 1/min(H,W)) in cycles/pixel; mean(P) = MSE (Parseval)",
        _power_normalized,
        _radial_normalized,
        _freqs_normalized,
        _stream_normalized,
        _rebuild_normalized,
        centred=False,
        power_label="error power |FFT(e)|\u00b2 / HW",
        annular=True,
    ),
    "paper": Convention(
        "paper",
        "Celarek et al. 2019: central square crop, P = |fftshift(fft2(e))|^2 unnormalised; polar resampling (4s angles, bilinear, clamped) at radii 0..floor((s-1)/2), frequency r/s cycles/pixel",
        _power_paper,
        _radial_paper,
        _freqs_paper,
        _stream_paper,
        _rebuild_paper,
        centred=True,
        power_label="error power |FFT(e)|\u00b2",
    ),
}


def convention_of(name: str | None) -> Convention:
    """The :class:`Convention` an analysis names (``options["convention"]``); ``normalized`` for an older one that names none.

    Examples
    --------
    >>> convention_of("paper").centred, convention_of(None).name
    (True, 'normalized')
    """
    return CONVENTIONS[check_choice("convention", name, CONVENTIONS)] if name else CONVENTIONS["normalized"]


def power_spectrum(e: np.ndarray, *, convention: str = "normalized") -> np.ndarray:
    """The 2D power spectrum of an error image.

    Parameters
    ----------
    e
        ``H x W`` or ``H x W x c`` error image; channels are averaged.
    convention
        ``"normalized"`` (DC at ``[0, 0]``, not shifted) or ``"paper"``
        (central square, fftshifted: DC at ``[s // 2, s // 2]``).

    Examples
    --------
    Parseval: the mean of the normalized spectrum is the MSE.

    >>> e = np.random.default_rng(0).normal(size=(6, 9))
    >>> bool(np.isclose(power_spectrum(e).mean(), np.mean(e**2)))
    True
    """
    check_choice("convention", convention, CONVENTIONS)
    return CONVENTIONS[convention].power(_as_stack(e))


def radial_average(p: np.ndarray, *, convention: str = "normalized") -> np.ndarray:
    """Radial average of a spectrum from :func:`power_spectrum` (same convention)."""
    check_choice("convention", convention, CONVENTIONS)
    return CONVENTIONS[convention].radial(np.asarray(p, dtype=np.float64))


def radial_frequencies(height: int, width: int, *, convention: str = "normalized") -> np.ndarray:
    """Cycles per pixel of each radial bin for an ``height x width`` error image.

    Examples
    --------
    >>> radial_frequencies(8, 8, convention="paper")
    array([0.   , 0.125, 0.25 , 0.375])
    """
    check_choice("convention", convention, CONVENTIONS)
    return CONVENTIONS[convention].frequencies(int(height), int(width))


def radial_spectrum(e: np.ndarray, *, convention: str = "normalized") -> tuple[np.ndarray, np.ndarray]:
    """``(P, radial average of P)`` of one error image.

    The same as :func:`power_spectrum` and :func:`radial_average` up to
    rounding, computed as the pipeline does (:func:`streaming_terms`): one
    real FFT, and for ``paper`` the polar average applied to the half
    spectrum.
    """
    check_choice("convention", convention, CONVENTIONS)
    half, radial = streaming_terms(e, convention)
    return full_from_streaming(half, np.shape(e)[1], convention), radial
