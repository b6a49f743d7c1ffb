"""What check's read pass measures beside the moments: independence and self-convergence."""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit.errors import InputError
from ese_toolkit.gates import check


def _exponential(n: int, seed: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ref = np.full((32, 32), 2.0)
    return scale * rng.exponential(2.0, (n, 32, 32)), ref


def test_identical_renders_without_the_reference_variance_are_a_setup_error():
    x, ref = _exponential(24, 0)
    copies = np.repeat(x[:1], 24, axis=0)  # a seed left fixed: every render the same
    with pytest.raises(InputError, match="all 24 renders are identical .*reference_std"):
        check(copies, ref)
    with pytest.raises(InputError, match="all 24 renders are identical .*equal to the reference"):
        check(np.repeat(ref[None] * (1 + 1e-8), 24, axis=0), ref)  # copies of the reference (to its last bits): never a pass


def test_black_renders_against_a_positive_reference_with_its_variance_are_biased():
    # issue 21: a renderer that writes black. 16 runs of the reference give its variance (Welch's path)
    rng = np.random.default_rng(7)
    runs = rng.exponential(2.0, (16, 32, 32))
    black = np.zeros((24, 32, 32))
    r = check(black, reference_runs=runs)
    assert r.verdict == "biased" and r.rejected_by and "whole image" in r.rejected_by
    assert r.messages[0].startswith("biased: all 24 renders are identical") and r.image_bias == pytest.approx(-1.0)
    # the same from a std image and its sample count; the 4x4 block of the map is where the reference is brightest
    ref = np.full((32, 32), 2.0)
    r2 = check(black, ref, reference_std=np.full((32, 32), 2.0), reference_n=4096)
    assert r2.verdict == "biased" and r2.image_statistic < -30  # z = -2 / (2 sqrt(1 + 1/4096) / 32) = -32
    assert r2.image_statistic == pytest.approx(-2.0 / (2.0 * np.sqrt(1 + 1 / 4096) / 32), rel=1e-9)


def test_identical_unbiased_renders_are_not_called_biased_by_the_prediction_test():
    # a fixed seed on an unbiased renderer: one draw of unit variance q^2 is within the prediction interval,
    # so no BIASED verdict, and no pass either: the setup error says the renders are copies
    rng = np.random.default_rng(8)
    biased = refused = 0
    for _ in range(40):
        one = rng.normal(1.0, 0.5, (16, 16))
        try:
            biased += check(np.repeat(one[None], 8, axis=0), np.ones((16, 16)), reference_std=np.full((16, 16), 0.5), reference_n=1000).verdict == "biased"
        except InputError as exc:
            refused += "all 8 renders are identical" in str(exc) and "within the reference's own noise" in str(exc)
    assert biased <= 2 and biased + refused == 40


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
