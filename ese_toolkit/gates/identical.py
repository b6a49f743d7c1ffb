r"""Identical renders: N copies of one image are one render, never a pass.

When every render decodes to the same pixels (one
:func:`~ese_toolkit.independence.pixel_digest`: a seed left fixed, one file
copied, or a renderer that writes black) the renders have no variance to
test with. Without the reference's variance nothing can be tested and the
run stops (:func:`refuse_identical`, a setup error). With it
(``reference_std``/``reference_n`` or ``reference_runs``) the copies are
tested as **one draw** ``c`` against the reference ``r``: under "unbiased"
``c - r`` has variance ``Var(render) + q^2 / n``, and a render that averages
at least one reference unit (a sample for ``reference_std``, a run for
``reference_runs``) has ``Var(render) <= q^2``, so

.. math:: z = \frac{\operatorname{shrink}(c - r, \mathrm{tol})}{q \sqrt{1 + 1/n}}

is a conservative prediction z-test (Student on ``n - 1`` degrees of freedom),
per pixel and for the whole-image mean (``q^2`` summed over pixels, as for
independent pixels). A black render against a positive reference has an
image-mean z of about ``sqrt(H W)`` times the reference's signal-to-noise.
Copies the test does not reject are refused too: identical renders are
never a pass.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .corrections import correct
from .image import ImageTest
from .pixel import t_test
from .result import LevelResult
from .screen import z_for

__all__ = ["all_identical", "refuse_identical", "identical_tests"]


def all_identical(digests: tuple[str, ...]) -> bool:
    """Whether at least two renders were read and all have one digest.

    Examples
    --------
    >>> all_identical(("a", "a", "a")), all_identical(("a", "b")), all_identical(("a",))
    (True, False, False)
    """
    return len(digests) >= 2 and len(set(digests)) == 1


def refuse_identical(n: int, digest: str, *, equal: bool, bias: float, has_variance: bool, z: float | None = None) -> None:
    """Raise the setup error for identical renders: equal to the reference, no reference variance to test them
    with, or (``z``: the prediction test ran) not rejected by it, which is no pass either."""
    head = f"all {n} renders are identical (one pixel digest, {digest[:12]}...: a seed left fixed, one file copied, or a constant output)"
    if z is not None:
        raise InputError(
            f"{head}; as one draw they are within the reference's own noise (whole-image mean {bias:+.3%}, prediction z = {z:.3g}), "
            "which is no pass: render with independent seeds"
        )
    if equal:
        raise InputError(f"{head} and equal to the reference: nothing varies, so nothing is tested; render with independent seeds")
    if not has_variance:
        raise InputError(
            f"{head}; they differ from the reference (whole-image mean {bias:+.3%}), but with no variance among the renders a test "
            "needs the reference's own (reference_std with reference_n, or reference_runs); render with independent seeds"
        )


def identical_tests(value: np.ndarray, ref: np.ndarray, unit_var: np.ndarray, n_ref: int, *, tol: np.ndarray | None,
                    image_tol: np.ndarray | None, alpha_pixels: float, alpha_image: float, correction: str) -> tuple[LevelResult, ImageTest]:
    """The per-pixel and whole-image prediction tests of one constant image ``value`` (``H x W x c``).

    ``unit_var`` is the reference's variance of one unit (sample or run) per
    pixel; pixels where it is 0 are not tested (a deterministic reference).
    """
    v = np.asarray(unit_var, dtype=np.float64) * (1.0 + 1.0 / n_ref)
    zero = np.zeros_like(v)
    # t_test divides the reference's variance by its count: pass v * n so the standard error is sqrt(v), df n - 1
    t, p, _, _ = t_test(value, zero, 2, ref, v * n_ref, n_ref, tol)
    ok = v > 0
    pv = np.where(ok, p, np.nan)
    adj = np.full(pv.shape, np.nan)
    if ok.any():
        adj[ok] = correct(pv[ok], correction)
    failing = np.nan_to_num(adj, nan=1.0) < alpha_pixels
    tt = np.where(ok, t, np.nan)
    level = LevelResult(
        tile=1, alpha=alpha_pixels, z=z_for(alpha_pixels, value.size), n_elements=int(value.size), n_tested=int(ok.sum()),
        n_constant=0, untestable=int((~ok).sum()), p_value=float(np.nanmin(adj)) if ok.any() else 1.0, failing=int(failing.sum()),
        statistic=float(np.nanmax(np.abs(tt))) if ok.any() else 0.0, skewness=float("nan"), renders_needed=None,
        p_map=pv, p_adjusted=adj, t_map=tt,
    )
    return level, _image_test(value, ref, v, n_ref, image_tol, alpha_image)


def _image_test(value, ref, v, n_ref, image_tol, alpha) -> ImageTest:
    hw = float(value.shape[0] * value.shape[1])
    c, r = value.mean(axis=(0, 1)), ref.mean(axis=(0, 1))
    iv = v.sum(axis=(0, 1)) / hw**2
    t, p, _, _ = t_test(c, np.zeros_like(c), 2, r, iv * n_ref, n_ref, image_tol)
    p = np.asarray(p, dtype=float).ravel()
    j = int(np.argmin(p))
    pj = float(correct(p, "sidak").min())
    rj = float(np.asarray(r).ravel()[j])
    bias = float((np.asarray(c).ravel()[j] - rj) / rj) if rj != 0 else float("nan")
    method = "prediction z-test of the identical renders' image mean against the reference with its own per-unit variance"
    return ImageTest(pj, float(np.asarray(t).ravel()[j]), bias, method, 0.0, True, None)
