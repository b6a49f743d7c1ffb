"""What check's read pass measures beside the moments: independence and self-convergence."""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit.gates import check


def _exponential(n: int, seed: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ref = np.full((32, 32), 2.0)
    return scale * rng.exponential(2.0, (n, 32, 32)), ref


def test_identical_renders_are_inconclusive_not_biased():
    x, ref = _exponential(24, 0)
    copies = np.repeat(x[:1], 24, axis=0)  # a seed left fixed: every render the same
    r = check(copies, ref)
    assert r.verdict == "inconclusive" and not r.passed
    assert any("not independent" in m and "array_0000" in m for m in r.messages)


def test_a_few_repeated_renders_block_a_biased_verdict():
    x, ref = _exponential(24, 1, scale=0.5)  # biased by half, but half the renders are copies
    x[12:] = x[:12]
    r = check(x, ref)
    assert r.verdict == "inconclusive"
    assert any("12 of 24 repeat" in m for m in r.messages)


@pytest.mark.parametrize("seed", range(5))
def test_independent_unbiased_renders_raise_no_independence_reason(seed):
    x, ref = _exponential(24, 10 + seed)
    r = check(x, ref)
    assert not any("independent" in m for m in r.inconclusive_reasons)


def test_self_convergence_verdict_is_in_the_messages():
    x, ref = _exponential(32, 3)
    ok = [m for m in check(x, ref).messages if m.startswith("self-convergence")]
    assert len(ok) == 1 and "consistent with 1/k" in ok[0]
    low = [m for m in check(0.8 * x, ref).messages if m.startswith("self-convergence")]
    assert len(low) == 1 and "levels off" in low[0]


def test_compare_is_inconclusive_when_a_side_repeats_renders():
    from ese_toolkit.analysis import analyze
    from ese_toolkit.gates import compare

    x, ref = _exponential(24, 4)
    y, _ = _exponential(24, 5)
    y[12:] = y[:12]  # the candidate's second batch reused the first batch's seeds
    base = analyze(x, ref, workers=1, examples=False, warn=False)
    cand = analyze(y, ref, workers=1, examples=False, warn=False)
    r = compare(base, cand, n_boot=500)
    assert r.verdict == "inconclusive" and r.failed
    assert "candidate" in r.messages[0] and "not independent" in r.messages[0]
    ok = compare(base, analyze(_exponential(24, 6)[0], ref, workers=1, examples=False, warn=False), n_boot=500)
    assert ok.verdict != "inconclusive"
