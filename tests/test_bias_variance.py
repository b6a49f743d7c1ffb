"""The bias² / variance split of E[MSE] (ese_toolkit.analysis.bias): exact identity, plain formula, calibration, power."""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit import analyze
from ese_toolkit.analysis.bias import bias_variance, plain_bias2


def _set(rng, n, shape, *, bias=0.0, sigma=0.3):
    ref = rng.uniform(0.2, 1.0, size=shape)
    return ref, [ref + bias + rng.normal(0.0, sigma, size=shape) for _ in range(n)]


def _run(ref, renders, **kw):
    return analyze(renders, ref, workers=1, examples=False, warn=False, **kw)


@pytest.mark.parametrize("color, shape", [("luminance", (12, 17)), ("rgb", (9, 10, 3))])
def test_split_is_exact_and_matches_the_plain_formula(color, shape):
    rng = np.random.default_rng(3)
    ref, renders = _set(rng, 25, shape, bias=0.05)
    res = _run(ref, renders, color=color)
    b2, var = res.bias_variance
    assert b2.value + var == res.expected_mse.value  # to the last bit
    s = res.summary()
    assert s["bias2"]["value"] + s["variance"]["value"] == s["expected_mse"]["value"]
    lum = np.array([0.212671, 0.715160, 0.072169])
    e = np.stack(renders) - ref
    if color == "luminance" and e.ndim == 4:
        e = e @ lum
    np.testing.assert_allclose(b2.value, plain_bias2(e), rtol=1e-10)
    np.testing.assert_allclose(var, np.mean(e.var(axis=0, ddof=1)), rtol=1e-10)
    # the split of the per-render mean: mean_n e_n^2 = ebar^2 + (N-1)/N s^2
    np.testing.assert_allclose(res.expected_mse.value, np.mean(np.square(e)), rtol=1e-12)
    np.testing.assert_allclose(res.mean_error_image.reshape(e.shape[1:]), e.mean(axis=0), rtol=1e-10, atol=1e-14)  # the bias panel's image


def test_unbiased_sets_give_bias2_near_zero_within_its_interval():
    rng = np.random.default_rng(11)
    hits, values = 0, []
    trials = 40
    for _ in range(trials):
        ref, renders = _set(rng, 20, (16, 16))
        b2, var = _run(ref, renders).bias_variance
        values.append(b2.value / var)
        hits += b2.low <= 0.0 <= b2.high
    assert hits >= 34  # 95% intervals: 38 expected; 34 of 40 is below 1% lower tail
    assert hits < trials or np.ptp(values) > 0  # not a trivially infinite interval
    assert abs(np.mean(values)) < 0.01  # unbiased: E[bias2] = 0 (relative to sigma^2)


def test_constant_bias_gives_b_squared():
    rng = np.random.default_rng(5)
    b = 0.1
    covered = 0
    for _ in range(20):
        ref, renders = _set(rng, 20, (16, 16), bias=b)
        b2, var = _run(ref, renders).bias_variance
        np.testing.assert_allclose(var, 0.09, rtol=0.1)
        covered += b2.low <= b * b <= b2.high
        assert b2.low > 0.0  # the bias is seen: the interval excludes 0
        np.testing.assert_allclose(b2.value, b * b, rtol=0.3)
    assert covered >= 16


def test_interval_width_matches_the_spread_over_trials():
    """The Hoeffding standard error is the spread of bias2 over seeded trials (a wrong variance formula fails this)."""
    rng = np.random.default_rng(8)
    n, shape = 30, (10, 10)
    vals, halves = [], []
    for _ in range(200):
        e = rng.normal(0.2, 1.0, size=(n, *shape))
        pairs = np.array([(i, i + 1) for i in range(n - 1)])
        d = np.square(e[1:] - e[:-1]).sum(axis=(1, 2))
        mse = np.square(e).mean(axis=(1, 2))
        s2 = e.var(axis=0, ddof=1)
        b2, _ = bias_variance(mse.mean(), s2.sum(), e[0].size, n=n, mse=mse, pair_index=pairs, pair_sq_diff=d,
                              bias_noise_sum=float(np.sum((e.mean(axis=0) ** 2 - s2 / n) * s2)))
        vals.append(b2.value)
        halves.append((b2.high - b2.low) / 2 / 1.959964)
    np.testing.assert_allclose(np.median(halves), np.std(vals, ddof=1), rtol=0.2)
    np.testing.assert_allclose(np.mean(vals), 0.04, atol=0.005)


def test_no_pairs_means_no_interval():
    b2, var = bias_variance(1.0, 50.0, 100, n=5)
    assert b2.value + var == 1.0 and np.isnan(b2.low) and not b2.reliable


def test_saved_and_loaded_keeps_the_split_and_the_console_prints_it(render_folder, tmp_path):
    import json

    from typer.testing import CliRunner

    from ese_toolkit import load
    from ese_toolkit.cli.app import app

    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(render_folder), "--out", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["bias2"]["value"] + s["variance"]["value"] == s["expected_mse"]["value"]
    assert s["bias2"]["low"] <= s["bias2"]["value"] <= s["bias2"]["high"] and "Hoeffding" in s["estimators"]["bias2"]
    line = next(x for x in r.output.splitlines() if "bias\u00b2 =" in x)
    assert f"{s['bias2']['value']:.4g}" in line and f"variance = {s['variance']['value']:.4g}" in line
    back = load(out)
    b2, var = back.bias_variance
    assert (out / "mean_error.exr").is_file() and back.mean_error_image.shape[:2] == (back.height, back.width)
    assert (b2.value, b2.low, b2.high, var) == pytest.approx((s["bias2"]["value"], s["bias2"]["low"], s["bias2"]["high"], s["variance"]["value"]), rel=1e-6)
