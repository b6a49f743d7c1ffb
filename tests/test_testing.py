"""ese_toolkit.testing: assertions a renderer's pytest suite calls (issue 19)."""

import re

import numpy as np
import pytest

from ese_toolkit.testing import assert_not_worse, assert_unbiased

REF = np.full((16, 16), 0.5)


def _renders(seed, *, bias=1.0, sigma=0.05, n=16, shape=(16, 16)):
    r = np.random.default_rng(seed)
    return bias * np.full(shape, 0.5) + r.normal(0, sigma, (n, *shape))


def _skewed(seed=5, n=4):
    """Lognormal (sigma 1.5) pixels at N = 4: far too skewed for a calibrated verdict."""
    r = np.random.default_rng(seed)
    return r.lognormal(0, 1.5, (n, 32, 32)) / np.exp(1.125), np.ones((32, 32))


def test_unbiased_passes_and_a_10_percent_bias_raises_with_the_messages():
    res = assert_unbiased(_renders(1), REF)
    assert res.verdict == "unbiased" and res.n == 16
    with pytest.raises(AssertionError) as e:
        assert_unbiased(_renders(2, bias=1.1), REF)
    text = str(e.value)
    assert text.startswith("renders are biased against the reference (ese check, alpha = 0.01)")
    assert "rejected by" in text
    rel = float(re.search(r"whole-image mean \+([0-9.]+)% vs reference", text).group(1))
    assert 9.5 < rel < 10.5  # the verdict's own estimate of the 10% bias, within 3 standard errors (0.05/0.5/sqrt(16 x 256) = 0.16%)


def test_calibration_and_power_over_seeded_trials():
    # 20 unbiased sets: false alarms ~ Binomial(20, 0.01); 3 or more has probability 0.001.
    alarms = 0
    for seed in range(20):
        try:
            assert_unbiased(_renders(100 + seed, n=12), REF)
        except AssertionError:
            alarms += 1
    assert alarms <= 2
    # a 10% bias at the same noise is caught every time
    for seed in range(10):
        with pytest.raises(AssertionError):
            assert_unbiased(_renders(200 + seed, bias=1.1, n=12), REF)
    # a 1% bias is below what 12 renders at sigma 0.05 resolve per pixel, but the whole-image test sees it over 256 pixels
    caught = 0
    for seed in range(10):
        try:
            assert_unbiased(_renders(300 + seed, bias=1.01, n=12), REF)
        except AssertionError:
            caught += 1
    assert caught >= 8


def test_folders_as_inputs(render_folder):
    res = assert_unbiased(render_folder / "renders", render_folder / "reference.exr", color="rgb")
    assert res.verdict == "unbiased" and res.n == 12
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(render_folder / "renders", np.full((24, 32, 3), 0.45))


def test_inconclusive_fails_by_default_skips_or_passes_on_request():
    renders, ref = _skewed()
    with pytest.raises(AssertionError) as e:
        assert_unbiased(renders, ref)
    assert str(e.value).startswith("the bias check is inconclusive") and "renders" in str(e.value)
    with pytest.raises(pytest.skip.Exception, match="inconclusive"):
        assert_unbiased(renders, ref, inconclusive="skip")
    assert assert_unbiased(renders, ref, inconclusive="pass").verdict == "inconclusive"
    with pytest.raises(ValueError, match="inconclusive must be one of"):
        assert_unbiased(renders, ref, inconclusive="maybe")


def test_not_worse_passes_equal_noise_and_raises_on_regression_and_bias():
    base = _renders(1, sigma=0.1, n=30)
    res = assert_not_worse(base, _renders(2, sigma=0.1, n=30), reference=REF, workers=1, n_boot=2000)
    assert res.verdict == "pass" and res.low < 1 < res.high and res.bias is not None
    with pytest.raises(AssertionError) as e:  # sqrt(2) x the noise: twice the E[MSE]
        assert_not_worse(base, _renders(3, sigma=0.1 * np.sqrt(2), n=30), reference=REF, workers=1, n_boot=2000)
    assert "fails the regression gate" in str(e.value) and ": regression\n" in str(e.value) and "E[MSE] ratio" in str(e.value)
    with pytest.raises(AssertionError) as e:  # less noise but 10% too bright: an "improvement" that is wrong
        assert_not_worse(base, _renders(4, sigma=0.05, bias=1.1, n=30), reference=REF, workers=1, n_boot=2000)
    assert "biased candidate" in str(e.value) and "candidate BIASED" in str(e.value)


def test_not_worse_inconclusive_policy():
    renders, ref = _skewed(n=6)
    other, _ = _skewed(seed=6, n=6)
    with pytest.raises(AssertionError, match="inconclusive"):
        assert_not_worse(renders, other, reference=ref, workers=1, n_boot=1000)
    with pytest.raises(pytest.skip.Exception):
        assert_not_worse(renders, other, reference=ref, workers=1, n_boot=1000, inconclusive="skip")
    assert assert_not_worse(renders, other, reference=ref, workers=1, n_boot=1000, inconclusive="pass").is_inconclusive
