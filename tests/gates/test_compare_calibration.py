"""`compare` when the two sides' MSE distributions differ in shape: calibration, power, interval coverage.

The MSE generators are those of benchmarks/calibrate_compare.py (light: chi-square
MSE of 256 Gaussian pixels; heavy: a log-normal per-render noise scale, tau 0.8),
re-implemented here so the tests do not import the benchmarks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ese_toolkit.gates.ratio import SideTail, mse_ratio_test, ratio_verdict, side_tail


def light(rng, n):
    return (rng.normal(0.0, 1.0, (n, 256)) ** 2).mean(axis=1)


def heavy(rng, n, tau=0.8):
    scale = np.exp(tau * rng.normal(size=(n, 1)) - tau * tau)
    return ((scale * rng.normal(0.0, 1.0, (n, 256))) ** 2).mean(axis=1)


def _verdicts(gen_b, gen_c, n, alpha, trials, seed, truth=1.0):
    rng = np.random.default_rng(seed)
    out, covered = [], 0
    for t in range(trials):
        r = mse_ratio_test(gen_b(rng, n), gen_c(rng, n), seed=t, n_boot=500)
        out.append(ratio_verdict(r, alpha)[0])
        covered += r.low <= truth <= r.high
    return np.array(out), covered / trials


@pytest.mark.parametrize("roles", ["heavy baseline", "heavy candidate"])
def test_different_tails_at_equal_mse_rarely_give_a_wrong_verdict(roles):
    # Equal E[MSE], N = 40, alpha 0.05. The permutation test this replaced gave
    # "regression" or "improvement" 24% of the time here; inconclusive is allowed.
    gb, gc = (heavy, light) if roles == "heavy baseline" else (light, heavy)
    v, _ = _verdicts(gb, gc, 40, 0.05, 200, seed=3 if roles == "heavy baseline" else 4)
    wrong = np.isin(v, ["regression", "improvement"]).mean()
    assert wrong <= 0.10, (roles, dict(zip(*np.unique(v, return_counts=True))))
    if roles == "heavy candidate":
        # a candidate this skewed (almost) never passes: its mean is likely low (fireflies not yet seen)
        assert (v == "pass").mean() <= 0.05


def test_equal_light_sets_are_calibrated_and_the_interval_covers():
    v, cov = _verdicts(light, light, 40, 0.05, 200, seed=5)
    assert (v == "inconclusive").sum() == 0
    # one-sided tests at 0.05 each way; binomial SE of each rate ~0.015
    assert (v == "regression").mean() <= 0.05 + 0.035
    assert (v == "improvement").mean() <= 0.05 + 0.035
    assert 0.92 <= cov <= 0.98


def test_interval_coverage_with_different_moderate_shapes():
    # gamma(2) against log-normal(sigma 0.5) MSE at equal means (both reliable at N=40): 95% interval coverage
    gb = lambda r, n: r.gamma(2.0, 0.5, n)  # noqa: E731
    gc = lambda r, n: r.lognormal(-0.125, 0.5, n)  # noqa: E731
    v, cov = _verdicts(gb, gc, 40, 0.05, 200, seed=6)
    assert 0.91 <= cov <= 0.98, cov


def test_twice_the_variance_is_caught_at_n60():
    rng = np.random.default_rng(43)
    for gen in (light, lambda r, n: r.gamma(4.0, 0.25, n)):
        caught = 0
        for i in range(20):
            r = mse_ratio_test(gen(rng, 60), 2 * gen(rng, 60), seed=i, n_boot=500)
            caught += ratio_verdict(r, 0.005)[0] == "regression" and r.low > 1
        assert caught >= 19


def test_added_fireflies_do_not_pass_silently():
    # the candidate adds rare large MSE terms (ratio ~1.6): flagged as a regression or inconclusive in about half the sets
    rng = np.random.default_rng(8)
    flagged = 0
    for i in range(40):
        base = light(rng, 40)
        cand = light(rng, 40) + (rng.random(40) < 0.1) * 6.0 * rng.exponential(1.0, 40)
        flagged += ratio_verdict(mse_ratio_test(base, cand, seed=i, n_boot=500), 0.05)[0] in ("regression", "inconclusive")
    assert flagged >= 16  # measured 21/40; ratio ~1.6, the fireflies in 10% of the renders


def test_side_tail_diagnostics():
    rng = np.random.default_rng(9)
    t = side_tail(rng.lognormal(0, 1.6, 40))
    assert isinstance(t, SideTail) and not t.reliable and t.renders_needed > 40
    t = side_tail(np.r_[np.ones(30), 60.0])
    assert t.heavy_tail_observed and t.max_share == pytest.approx(2 / 3) and t.reliable
    assert set(t.to_dict()) == {"n", "log_spread", "renders_needed", "max_share", "heavy_tail_observed", "reliable"}


def test_inconclusive_verdict_says_how_many_renders():
    rng = np.random.default_rng(10)
    r = mse_ratio_test(light(rng, 40), heavy(rng, 40), n_boot=500)
    v, why = ratio_verdict(r, 0.05)
    assert v == "inconclusive"
    n = int(why.split("about ")[1].split()[0])
    assert n == r.candidate_tail.renders_needed > 40 and "add renders" in why
    assert math.isfinite(r.ratio)
