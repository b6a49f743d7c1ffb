"""The regression gate's mode, time ratio and timing warnings (ese_toolkit.gates.timing), by seeded simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ese_toolkit.errors import InputError
from ese_toolkit.gates.timing import CV_WARN, comparison_mode, ratio_gate, time_ratio, timing_warnings

N = 40


def _spp(v, n=N):
    return np.full(n, float(v))


@pytest.mark.parametrize(
    ("tb", "tc", "sb", "sc", "forced", "equal_time", "says"),
    [
        (1.0, 2.0, 4, 4, None, False, "both sides at 4 spp"),
        (1.0, 4.0, 4, 16, None, True, "spp differ (4 vs 16 spp)"),
        (1.0, 4.0, None, 16, None, True, "spp unknown (? vs 16 spp)"),
        (None, 4.0, 4, 16, None, False, "render times unknown for the baseline"),
        (1.0, None, None, None, None, False, "render times unknown for the candidate"),
        (1.0, 2.0, 4, 4, True, True, "rests on the timing of two runs"),
        (1.0, 4.0, 4, 16, False, False, "different sample budgets"),
        (1.0, 2.0, 16.0574, 16.03, None, False, "both sides at 16.0574 spp"),  # LuxCore's fractional spp: the same within 1%
    ],
)
def test_comparison_mode(tb, tc, sb, sc, forced, equal_time, says):
    t = lambda v: None if v is None else np.full(N, v)  # noqa: E731
    s = lambda v: None if v is None else _spp(v)  # noqa: E731
    et, why = comparison_mode(t(tb), t(tc), baseline_spp=s(sb), candidate_spp=s(sc), n_baseline=N, n_candidate=N, equal_time=forced)
    assert et is equal_time and says in why, why
    assert why.startswith("equal-time" if equal_time else "equal-sample")


def test_comparison_mode_partial_or_bad_times():
    t = np.full(N, 0.2)
    part = t.copy()
    part[3] = np.nan
    assert comparison_mode(part, t, n_baseline=N, n_candidate=N)[0] is False
    assert comparison_mode(t[:-1], t, n_baseline=N, n_candidate=N)[0] is False  # one time short
    with pytest.raises(InputError, match="unknown for the baseline"):
        comparison_mode(part, t, n_baseline=N, n_candidate=N, equal_time=True)
    nan_spp = _spp(4)
    nan_spp[0] = np.nan
    assert comparison_mode(t, t, baseline_spp=nan_spp, candidate_spp=_spp(4), n_baseline=N, n_candidate=N)[0] is True


def test_time_ratio_is_the_ratio_of_mean_times_and_its_interval_covers():
    rng = np.random.default_rng(11)
    tb, tc = rng.gamma(6.25, 0.17 / 6.25, N), rng.gamma(6.25, 0.25 / 6.25, N)  # CV 0.4
    r = time_ratio(tb, tc, n_boot=500)
    assert r.ratio == pytest.approx(tc.mean() / tb.mean(), rel=1e-12)
    assert r.baseline_cv == pytest.approx(tb.std(ddof=1) / tb.mean()) and r.label == "timing measured in two runs"
    assert "mean times" in r.method and r.low < r.ratio < r.high
    covered = 0
    for i in range(150):
        b, c = rng.gamma(6.25, 0.17 / 6.25, N), rng.gamma(6.25, 0.25 / 6.25, N)
        x = time_ratio(b, c, seed=i, n_boot=400)
        covered += x.low <= 0.25 / 0.17 <= x.high
    assert 0.90 <= covered / 150 <= 0.99, covered


def test_timing_warnings():
    rng = np.random.default_rng(12)
    wide = time_ratio(rng.gamma(6.25, 0.04, N), rng.gamma(6.25, 0.04, N), n_boot=300)  # CV 0.4 each
    narrow = time_ratio(rng.gamma(400, 1e-3, N), rng.gamma(400, 1e-3, N), n_boot=300)  # CV 0.05, same mean
    w = timing_warnings(wide, equal_time=False, same_spp=True)
    assert sum(f"> {CV_WARN:g}" in x for x in w) == 2 and not any("two runs" in x for x in w)
    assert timing_warnings(narrow, equal_time=False, same_spp=True) == []
    assert any("come from two runs" in x for x in timing_warnings(narrow, equal_time=True, same_spp=False))
    slower = time_ratio(rng.gamma(400, 1e-3, N), rng.gamma(400, 2e-3, N), n_boot=300)
    assert any("mean render time differs" in x for x in timing_warnings(slower, equal_time=False, same_spp=True))
    assert not any("mean render time differs" in x for x in timing_warnings(slower, equal_time=True, same_spp=False))
    assert timing_warnings(None, equal_time=False, same_spp=True) == []


def _delta_se(m, t, *, paired):
    """The delta-method SE of log(mean m) + log(mean t), computed here independently (with or without the m-t covariance)."""
    n = m.size
    c = np.cov(m, t, ddof=1)
    v = c[0, 0] / m.mean() ** 2 + c[1, 1] / t.mean() ** 2 + (2 * c[0, 1] / (m.mean() * t.mean()) if paired else 0.0)
    return math.sqrt(v / n)


def test_equal_time_interval_holds_the_times_noise_and_the_pairing():
    """The equal-time interval is as wide as (MSE, time) pairs resampled together make it: wider than the MSE alone, narrower than unpaired."""
    rng = np.random.default_rng(13)
    n = 200
    z = rng.normal(size=(2, n))
    # per render: time log-normal (sigma 0.4); MSE strongly anti-correlated with it (a render that ran longer is less noisy)
    tb, tc = 0.2 * np.exp(0.4 * z[0]), 0.2 * np.exp(0.4 * z[1])
    mb = np.exp(-0.4 * z[0] + 0.05 * rng.normal(size=n))
    mc = np.exp(-0.4 * z[1] + 0.05 * rng.normal(size=n))
    g = ratio_gate(mb, mc, baseline_time=tb, candidate_time=tc, equal_time=True, n_boot=2000)
    half = (math.log(g.test.high) - math.log(g.test.low)) / (2 * 1.96)
    paired = math.hypot(_delta_se(mb, tb, paired=True), _delta_se(mc, tc, paired=True))
    unpaired = math.hypot(_delta_se(mb, tb, paired=False), _delta_se(mc, tc, paired=False))
    mse_only = math.hypot(mb.std(ddof=1) / mb.mean(), mc.std(ddof=1) / mc.mean()) / math.sqrt(n)
    assert unpaired > 2 * paired  # the design makes the pairing matter
    assert half == pytest.approx(paired, rel=0.2), (half, paired, unpaired, mse_only)
    # noisy times independent of the MSE widen the interval by their own noise; constant times leave the MSE's alone
    tb2, tc2 = 0.2 * np.exp(0.4 * rng.normal(size=n)), 0.2 * np.exp(0.4 * rng.normal(size=n))
    noisy = ratio_gate(mb, mc, baseline_time=tb2, candidate_time=tc2, equal_time=True, n_boot=2000).test
    flat = ratio_gate(mb, mc, baseline_time=np.full(n, 0.2), candidate_time=np.full(n, 0.2), equal_time=True, n_boot=2000).test
    hw = lambda r: (math.log(r.high) - math.log(r.low)) / (2 * 1.96)  # noqa: E731
    assert hw(noisy) == pytest.approx(math.hypot(_delta_se(mb, tb2, paired=True), _delta_se(mc, tc2, paired=True)), rel=0.2)
    assert hw(flat) == pytest.approx(mse_only, rel=0.2) and hw(noisy) > 1.2 * hw(flat)


def test_ratio_gate_metric_is_mean_mse_times_mean_time():
    rng = np.random.default_rng(14)
    mb, mc, tb, tc = rng.gamma(20, 0.05, N), rng.gamma(20, 0.05, N), rng.gamma(20, 0.01, N), rng.gamma(20, 0.02, N)
    g = ratio_gate(mb, mc, baseline_time=tb, candidate_time=tc, baseline_spp=_spp(4), candidate_spp=_spp(8), n_boot=300)
    assert g.equal_time and g.test.ratio == pytest.approx(mc.mean() * tc.mean() / (mb.mean() * tb.mean()), rel=1e-12)
    assert g.timing.ratio == pytest.approx(tc.mean() / tb.mean(), rel=1e-12) and not g.same_spp
    e = ratio_gate(mb, mc, baseline_time=tb, candidate_time=tc, baseline_spp=_spp(4), candidate_spp=_spp(4), n_boot=300)
    assert not e.equal_time and e.same_spp and e.test.ratio == pytest.approx(mc.mean() / mb.mean(), rel=1e-12)
