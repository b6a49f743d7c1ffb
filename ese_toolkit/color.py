"""Colour to the scalar error is computed on, and the relative-error forms.

References
----------
.. [1] A. Celarek et al. Quantifying the Error of Light Transport Algorithms.
   CGF 38(4), EGSR 2019: luminance weights and the relative mode with eps = 1e-3.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["LUMINANCE", "ColorMode", "COLOR_MODES", "RELATIVE_FORMS", "weighted_sum", "to_scalar", "error_image"]

#: Rec. 709 luminance weights, as in the paper's code.
LUMINANCE = np.array([0.212671, 0.715160, 0.072169])


def weighted_sum(planes: Sequence[np.ndarray], weights: Sequence[float]) -> np.ndarray:
    """``(w0 x0 + w1 x1) + w2 x2 ...`` in float64, in that order: the one luminance.

    The renders' C kernels (:func:`ese_toolkit.analysis.kernel.luminance`)
    perform the same operations in the same order, so the reference, the
    mean image and every render get the same bits.

    Examples
    --------
    >>> weighted_sum((np.ones(2, np.float32), np.ones(2)), (0.25, 0.5)).tolist()
    [0.75, 0.75]
    """
    y = np.multiply(planes[0], weights[0], dtype=np.float64)
    for p, w in zip(planes[1:], weights[1:]):
        y += np.multiply(p, w, dtype=np.float64)
    return y


def _luminance(x: np.ndarray) -> np.ndarray:
    if x.shape[-1] == 1:
        return np.asarray(x, dtype=np.float64)
    if x.shape[-1] < 3:
        raise ValueError(f"luminance needs 1 or >= 3 channels; got {x.shape[-1]}")
    return weighted_sum(tuple(x[..., c] for c in range(3)), LUMINANCE)[..., None]


def _rgb(x: np.ndarray) -> np.ndarray:
    return x  # every channel read (R,G,B by default; R,G,B,A or X,Y,Z when chosen)


def _luminance_std(std: np.ndarray) -> np.ndarray:
    # luminance of RGB std is bounded above by sum_c w_c s_c (perfectly correlated channels)
    return (std[:, :, :3] @ LUMINANCE)[:, :, None] if std.ndim == 3 and std.shape[2] >= 3 else to_scalar(std, "luminance")


def _rgb_std(std: np.ndarray) -> np.ndarray:
    return to_scalar(std, "rgb")


@dataclass(frozen=True)
class ColorMode:
    """One colour mode: the scalar the error is computed on, and what every stage needs to know of it.

    Calling it is its kernel, ``mode(H x W x C) -> H x W x c`` (float64).
    ``weights``: the channel weights of a weighted sum (the fused C kernels
    take them: ``None`` when every channel stays its own scalar);
    ``per_channel``: each channel read is tested and averaged on its own
    (then the channel count of the layout matters downstream);
    ``mse_over``: the words after "mean over pixels" in the MSE's estimator;
    ``std``: an upper bound of the scalar's std from the channels' std images.
    """

    name: str
    kernel: Callable[[np.ndarray], np.ndarray]
    weights: np.ndarray | None
    per_channel: bool
    mse_over: str
    std: Callable[[np.ndarray], np.ndarray]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.kernel(x)

    def out_channels(self, n_in: int | None) -> int:
        """Scalar channels per pixel for ``n_in`` channels read (``None``: RGB, 3)."""
        return int(n_in or 3) if self.per_channel else 1


#: Colour mode name -> :class:`ColorMode` (callable: ``f(H x W x C) -> H x W x c``): ``luminance`` (c = 1) or ``rgb`` (c = C, every channel read).
COLOR_MODES: dict[str, ColorMode] = {
    "luminance": ColorMode("luminance", _luminance, LUMINANCE, per_channel=False, mse_over="", std=_luminance_std),
    "rgb": ColorMode("rgb", _rgb, None, per_channel=True, mse_over=" and RGB channels", std=_rgb_std),
}

#: Relative-error form -> (description, ``f(d, r) -> scaled error``); the MSE of
#: the scaled error is the tool's relative MSE.
RELATIVE_FORMS: dict[str, tuple[str, Callable[[np.ndarray, np.ndarray], np.ndarray]]] = {
    "paper": ("d / (r + 1e-3)", lambda d, r: d / (r + 1e-3)),
    "simpleimageio": ("d / sqrt(r^2 + 0.01)  (tev, SimpleImageIO: d^2/(r^2+0.01))", lambda d, r: d / np.sqrt(r * r + 0.01)),
    "pbrt": ("d / (r + 0.01)  (pbrt-v4: d^2/(r+0.01)^2)", lambda d, r: d / (r + 0.01)),
}


def to_scalar(pixels: np.ndarray, color: str = "luminance") -> np.ndarray:
    """``H x W x C`` pixels in the colour mode's channels, as float64 ``H x W x c``.

    Examples
    --------
    >>> to_scalar(np.ones((1, 1, 3))).ravel()
    array([1.])
    """
    x = np.asarray(pixels, dtype=np.float64)
    if x.ndim == 2:
        x = x[:, :, None]
    return COLOR_MODES[color](x)


def error_image(
    render: np.ndarray,
    reference: np.ndarray,
    *,
    color: str = "luminance",
    relative: str | None = None,
    scale: float = 1.0,
) -> np.ndarray:
    """The error image ``e = Y(render) - Y(reference)``, ``H x W x c``.

    Parameters
    ----------
    render, reference
        ``H x W x C`` images (the reference already in scalar form is fine too).
    color
        ``"luminance"`` or ``"rgb"``.
    relative
        ``None`` for absolute error, else a key of :data:`RELATIVE_FORMS`.
    scale
        Multiplies the error; ``sqrt(mean render time)`` for time normalisation.

    Examples
    --------
    >>> e = error_image(np.full((2, 2, 3), 2.0), np.ones((2, 2, 3)))
    >>> float(e.mean())
    1.0
    """
    s = to_scalar(render, color)
    r = reference if reference.shape[-1] == s.shape[-1] and reference.dtype == np.float64 else to_scalar(reference, color)
    d = s - r
    if relative is not None:
        d = RELATIVE_FORMS[relative][1](d, r)
    if scale != 1.0:
        d = d * scale
    return d
