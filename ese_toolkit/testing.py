"""Assertions for a renderer's test suite, in the manner of :mod:`numpy.testing`.

- :func:`assert_unbiased`: the renders' mean is the reference's
  (:func:`ese_toolkit.gates.check`, the bias gate of ``ese check``);
- :func:`assert_not_worse`: the candidate's expected MSE is not worse than
  the baseline's, and the candidate is unbiased when a reference is known
  (:func:`ese_toolkit.gates.compare`, the regression gate of ``ese compare``).

Each raises :class:`AssertionError` with the verdict's messages when its
gate fails, and returns the gate's result otherwise. An inconclusive
verdict (too few renders for a calibrated test; the messages say how many
would settle it) fails by default; ``inconclusive="skip"`` skips the test
instead (``pytest.skip`` where pytest is importable, else
:class:`unittest.SkipTest`), ``inconclusive="pass"`` lets it pass. The
false-alarm rate of each assertion on an unbiased, unchanged renderer is
``alpha`` (docs/ci.md, "Measured calibration and power").

Both take arrays (an ``N x H x W`` or ``N x H x W x C`` stack of renders,
a list of images) or folders, as the gates do.
"""

from __future__ import annotations

from typing import Any

from ._validate import check_choice

__all__ = ["assert_unbiased", "assert_not_worse", "INCONCLUSIVE_ACTIONS"]

#: What an inconclusive verdict does: fail the test (default), skip it, or let it pass.
INCONCLUSIVE_ACTIONS = ("fail", "skip", "pass")


def _skip(message: str) -> None:
    """Skip the running test: ``pytest.skip`` where pytest is importable, else :class:`unittest.SkipTest`."""
    try:
        import pytest
    except ImportError:  # pragma: no cover - pytest is a test dependency
        import unittest

        raise unittest.SkipTest(message) from None
    pytest.skip(message)


def _text(title: str, messages: Any) -> str:
    return title + "\n" + "\n".join(f" {m}" for m in messages)


def _inconclusive(action: str, title: str, messages: Any) -> None:
    text = _text(title, messages)
    if action == "fail":
        raise AssertionError(text)
    if action == "skip":
        _skip(text)


def assert_unbiased(renders: Any, reference: Any, *, alpha: float = 0.01, inconclusive: str = "fail", **check_options: Any):
    """Raise an AssertionError unless the renders are unbiased against the reference.

    Parameters
    ----------
    renders
        A folder of renders, a glob, a list of files, or arrays (``N x H x W``
        or ``N x H x W x C``, or a list of images): many short independent
        renders of one algorithm.
    reference
        The reference image (a file or an array); ``None`` with
        ``reference_runs=...`` in ``check_options``.
    alpha
        The assertion's false-alarm rate on an unbiased renderer.
    inconclusive
        ``"fail"`` (default), ``"skip"`` or ``"pass"``: what an inconclusive
        verdict does (:data:`INCONCLUSIVE_ACTIONS`).
    **check_options
        Passed to :func:`ese_toolkit.gates.check` (``tile``, ``color``,
        ``reference_runs``, ``max_value``, ...).

    Returns
    -------
    CheckResult
        The bias gate's result, when it did not fail.

    Raises
    ------
    AssertionError
        When the renders are biased (or the verdict is inconclusive and
        ``inconclusive="fail"``), with every message of the verdict.

    See Also
    --------
    ese_toolkit.gates.check : the test, its method and its calibration.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> ref = np.full((16, 16), 0.5)
    >>> assert_unbiased(ref + rng.normal(0, 0.05, (16, 16, 16)), ref).verdict
    'unbiased'
    >>> assert_unbiased(1.1 * ref + rng.normal(0, 0.05, (16, 16, 16)), ref)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    AssertionError: renders are biased against the reference (ese check, alpha = 0.01)
     biased: rejected by ...
    """
    from .gates import check

    check_choice("inconclusive", inconclusive, INCONCLUSIVE_ACTIONS)
    result = check(renders, reference, alpha=alpha, **check_options)
    if result.verdict == "biased":
        raise AssertionError(_text(f"renders are biased against the reference (ese check, alpha = {alpha:g})", result.messages))
    if result.verdict == "inconclusive":
        _inconclusive(inconclusive, f"the bias check is inconclusive (ese check, alpha = {alpha:g})", result.messages)
    return result


def assert_not_worse(baseline: Any, candidate: Any, *, reference: Any = None, alpha: float = 0.01, inconclusive: str = "fail", **options: Any):
    """Raise an AssertionError when the candidate renderer is worse than the baseline, or biased.

    Parameters
    ----------
    baseline, candidate
        Render folders, folders saved by ``ese analyze --out``, analyses,
        or arrays of renders (as :func:`ese_toolkit.gates.compare` takes).
    reference
        The reference: both sides are analysed against it and the candidate
        is checked for bias (the ratio test and the bias check at
        ``alpha / 2`` each). ``None``: a render folder's own
        ``reference.exr``, else no bias check.
    alpha
        The assertion's false-alarm rate on an unchanged, unbiased renderer.
    inconclusive
        ``"fail"`` (default), ``"skip"`` or ``"pass"``: what an inconclusive
        gate does (:data:`INCONCLUSIVE_ACTIONS`).
    **options
        Passed to :func:`ese_toolkit.gates.compare` (``equal_time``,
        ``confidence``, ``seed``, ``workers``, ...).

    Returns
    -------
    CompareResult
        The regression gate's result, when it did not fail (``pass`` or
        ``improvement``).

    Raises
    ------
    AssertionError
        On a regression or a biased candidate (or an inconclusive gate with
        ``inconclusive="fail"``), with every message of the verdict.

    See Also
    --------
    ese_toolkit.gates.compare : the test, its method and its calibration.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> ref = np.full((16, 16), 0.5)
    >>> base = ref + rng.normal(0, 0.1, (30, 16, 16))
    >>> assert_not_worse(base, ref + rng.normal(0, 0.05, (30, 16, 16)), reference=ref, workers=1).verdict
    'improvement'
    >>> assert_not_worse(base, ref + rng.normal(0, 0.2, (30, 16, 16)), reference=ref, workers=1)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    AssertionError: the candidate fails the regression gate (ese compare, alpha = 0.01): regression
     regression: E[MSE] ratio candidate/baseline = ...
    """
    from .gates import compare

    check_choice("inconclusive", inconclusive, INCONCLUSIVE_ACTIONS)
    result = compare(baseline, candidate, reference=reference, alpha=alpha, inconclusive="fail", **options)
    if result.verdict == "regression" or result.biased:
        what = " and ".join(w for w, on in (("regression", result.verdict == "regression"), ("biased candidate", result.biased)) if on)
        raise AssertionError(_text(f"the candidate fails the regression gate (ese compare, alpha = {alpha:g}): {what}", result.messages))
    if result.is_inconclusive:
        _inconclusive(inconclusive, f"the comparison is inconclusive (ese compare, alpha = {alpha:g})", result.messages)
    return result
