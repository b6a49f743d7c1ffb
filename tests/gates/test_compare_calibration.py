"""`compare` when the two sides' MSE distributions differ in shape: calibration, power, interval coverage.

The MSE generators are those of benchmarks/calibrate_compare.py (light: chi-square
MSE of 256 Gaussian pixels; heavy: a log-normal per-render noise scale, tau 0.8),
re-implemented here so the tests do not import the benchmarks. The timing cases
(two-run times at equal spp, 4 vs 16 spp, a renderer twice as slow) go through
``ratio_gate``, the mode and ratio stage ``compare`` runs.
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


# ---------------------------------------------------------------- timing (issue 21), through ratio_gate: the stage compare runs


def _times(rng, n, mean, cv=0.4):
    """Render times of one run: gamma with mean ``mean`` and a 40% spread (as benchmarks/calibrate_compare.py)."""
    k = 1.0 / (cv * cv)
    return rng.gamma(k, mean / k, n)


def _timing_verdicts(spp_b, spp_c, t_b, t_c, trials, seed, *, equal_time=None, n=40, alpha=0.01):
    from ese_toolkit.gates.timing import ratio_gate

    rng = np.random.default_rng(seed)
    out = []
    for t in range(trials):
        mb, mc = light(rng, n) / spp_b, light(rng, n) / spp_c
        g = ratio_gate(mb, mc, baseline_time=_times(rng, n, t_b), candidate_time=_times(rng, n, t_c), baseline_spp=np.full(n, spp_b),
                       candidate_spp=np.full(n, spp_c), equal_time=equal_time, alpha=alpha, seed=t, n_boot=400)
        out.append((g.verdict, g.equal_time))
    return np.array([v for v, _ in out]), np.array([e for _, e in out])


def test_two_run_timing_at_equal_spp_gives_no_verdict_by_default():
    """Unbiased pairs at 4 spp, times from two runs (0.17 s / 0.25 s, 40% spread): the default compares E[MSE].

    The old default (equal time whenever both sides have times) calls nearly every pair a regression
    (measured 0.965 of 200 in benchmarks/calibrate_compare.py); this test fails under it.
    """
    v, et = _timing_verdicts(4, 4, 0.17, 0.25, 60, seed=21)
    assert not et.any()
    assert np.isin(v, ["regression", "improvement"]).sum() <= 3, dict(zip(*np.unique(v, return_counts=True)))  # 2 alpha of 60 is 1.2
    old, et_old = _timing_verdicts(4, 4, 0.17, 0.25, 20, seed=22, equal_time=True)
    assert et_old.all() and (old == "regression").sum() >= 16


def test_equal_time_at_4_vs_16_spp_with_proportional_times_is_calibrated():
    for spp_b, spp_c, seed in ((4, 16, 23), (16, 4, 24)):
        v, et = _timing_verdicts(spp_b, spp_c, 0.04 * spp_b, 0.04 * spp_c, 60, seed=seed)
        assert et.all()  # the spp differ and both sides know their times: equal time
        assert np.isin(v, ["regression", "improvement"]).sum() <= 3, (spp_b, spp_c, dict(zip(*np.unique(v, return_counts=True))))


def test_a_renderer_twice_as_slow_at_equal_noise_is_caught_in_equal_time():
    v, et = _timing_verdicts(4, 4, 0.17, 0.34, 20, seed=25, equal_time=True)
    assert et.all() and (v == "regression").sum() >= 19
    # at equal samples (the default at the same spp) it is the same noise: no regression, the time ratio says it is slower
    v, et = _timing_verdicts(4, 4, 0.17, 0.34, 20, seed=25)
    assert not et.any() and (v == "regression").sum() <= 1
