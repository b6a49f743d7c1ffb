"""Colour to the scalar error is computed on, and the relative-error forms.

References
----------
.. [1] A. Celarek et al. Quantifying the Error of Light Transport Algorithms.
   CGF 38(4), EGSR 2019: luminance weights and the relative mode with eps = 1e-3.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["LUMINANCE", "COLOR_MODES", "RELATIVE_FORMS", "to_scalar", "error_image"]

#: Rec. 709 luminance weights, as in the paper's code.
LUMINANCE = np.array([0.212671, 0.715160, 0.072169])


def _luminance(x: np.ndarray) -> np.ndarray:
    if x.shape[-1] == 1:
        return x
    if x.shape[-1] < 3:
        raise ValueError(f"luminance needs 1 or >= 3 channels; got {x.shape[-1]}")
    return (x[..., :3] @ LUMINANCE)[..., None]


def _rgb(x: np.ndarray) -> np.ndarray:
    return x  # every channel read (R,G,B by default; R,G,B,A or X,Y,Z when chosen)


#: Colour mode -> ``f(H x W x C) -> H x W x c``: ``luminance`` (c = 1) or ``rgb`` (c = C, every channel read).
COLOR_MODES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "luminance": _luminance,
    "rgb": _rgb,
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
