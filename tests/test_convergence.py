"""``ese_toolkit.rates``: the rate fit, its intervals, the proxy check, the result files."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import ese_toolkit as ese
from ese_toolkit.rates import Convergence, convergence, fit_rate, proxy_check, resample_sets, wls_line
from ese_toolkit.rates.fit import log_mean_variance
from ese_toolkit.errors import InputError
from ese_toolkit.render.toy import reference, render

from pathlib import Path

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"

BUDGETS = np.array([1.0, 4.0, 16.0, 64.0])


def _renderlike_mse(rng: np.random.Generator, b: float, n: int, *, pixels: int = 64, bias: float = 0.0) -> np.ndarray:
    """Per-render MSE of ``n`` renders at ``b`` samples: pixels average ``b`` zero-inflated, skewed samples (fireflies)."""
    draws = rng.exponential(1.0, (n, pixels, int(b))) * (rng.random((n, pixels, int(b))) < 0.2)
    # Lomax(5) fireflies: heavy, but with the finite fourth moment that makes Var(MSE) finite
    fire = (rng.random((n, pixels, int(b))) < 0.01) * rng.pareto(5.0, (n, pixels, int(b))) * 40
    x = draws + fire
    mu = 0.2 + 0.01 * 40 / 4.0  # mean of a sample: 0.2 * 1 + 0.01 * 40 * E[Lomax(5)] (= 1/4)
    e = x.mean(axis=2) - mu + bias
    return (e * e).mean(axis=1)


# ----------------------------------------------------------------- the WLS fit


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wls_line_matches_numpy_polyfit(seed):
    rng = np.random.default_rng(seed)
    x = np.log(BUDGETS)
    y = 0.3 - 1.1 * x + rng.normal(0, 0.2, 4)
    w = rng.uniform(0.5, 20, 4)
    a, s, se = wls_line(x, y, w)
    # polyfit minimises sum (w_p (y - fit))^2: w_p = sqrt(inverse variance)
    (s_np, a_np), cov = np.polyfit(x, y, 1, w=np.sqrt(w), cov="unscaled")
    assert a == pytest.approx(a_np, rel=1e-12)
    assert s == pytest.approx(s_np, rel=1e-12)
    assert se == pytest.approx(np.sqrt(cov[0, 0]), rel=1e-10)


def test_wls_line_exact_power_law_and_vectorised():
    x = np.log(BUDGETS)
    y = np.stack([np.log(2.0) - beta * x for beta in (0.5, 1.0, 1.7)])
    a, s, _ = wls_line(x, y, np.array([1.0, 3.0, 5.0, 9.0]))
    np.testing.assert_allclose(-s, [0.5, 1.0, 1.7], rtol=1e-12)
    np.testing.assert_allclose(np.exp(a), 2.0, rtol=1e-12)


def test_fit_rate_recovers_exact_rate():
    base = np.random.default_rng(3).exponential(1.0, 40)
    sets = [base * b**-1.3 for b in BUDGETS]  # same shape at every budget: means exactly C b^-1.3
    r = fit_rate(BUDGETS, resample_sets(sets, n_boot=300))
    assert r.value == pytest.approx(1.3, rel=1e-10)
    assert r.low <= 1.3 <= r.high


def test_log_mean_bias_correction_is_second_order_unbiased():
    # mean of n exponentials: E[log m] = log mu + digamma(n) - log n; the corrected log is closer.
    rng = np.random.default_rng(4)
    x = rng.exponential(1.0, (20000, 8))
    y, v = log_mean_variance(x.mean(axis=1), x.var(axis=1, ddof=1), 8)
    raw = np.log(x.mean(axis=1))
    assert abs(y.mean()) < abs(raw.mean()) / 2


def test_rate_interval_calibration_and_power_on_renderlike_noise():
    """Coverage of beta = 1 over seeded trials (unbiased), and rejection of it for a biased algorithm.

    (Over 150 trials of this noise the default bootstrap-t covers 1 in 89%,
    the percentile bootstrap in 83%; docs/convergence.md has the toy figures.)
    """
    method = "bootstrap-t"
    rng = np.random.default_rng(5)
    cover, reject = [], []
    for _ in range(20):
        sets = [_renderlike_mse(rng, b, 32, pixels=128) for b in BUDGETS]
        r = fit_rate(BUDGETS, resample_sets(sets, n_boot=400, seed=int(rng.integers(1 << 30))), method=method)
        cover.append(r.low <= 1.0 <= r.high)
        biased = [_renderlike_mse(rng, b, 32, pixels=128, bias=0.3) for b in BUDGETS]
        rb = fit_rate(BUDGETS, resample_sets(biased, n_boot=400, seed=1), method=method)
        reject.append(rb.p_rate_one < 0.05)
    assert 0.8 <= np.mean(cover) <= 1.0, np.mean(cover)
    assert np.mean(reject) >= 0.8, np.mean(reject)


def test_p_value_agrees_with_the_interval():
    rng = np.random.default_rng(6)
    for _ in range(10):
        sets = [_renderlike_mse(rng, b, 24, bias=0.25) for b in (1, 4, 16)]
        r = fit_rate(BUDGETS[:3], resample_sets(sets, n_boot=400))
        if abs(r.p_rate_one - 0.05) > 0.02:
            assert (r.low <= 1.0 <= r.high) == (r.p_rate_one > 0.05)


# ----------------------------------------------------------------- proxy check


def test_proxy_ratio_is_one_for_exact_scaling_and_flags_bias():
    base = np.random.default_rng(7).exponential(1.0, 50)
    exact = proxy_check(BUDGETS, resample_sets([base / b for b in BUDGETS], n_boot=300))
    assert exact[0] is None
    for r in exact[1:]:
        assert r.ratio == pytest.approx(1.0, rel=1e-12) and r.low <= 1.0 <= r.high and not r.excludes_one
    # a floor (squared bias) the proxy does not predict: measured/predicted grows with the budget
    biased = proxy_check(BUDGETS, resample_sets([base / b + 0.2 for b in BUDGETS], n_boot=300))
    m = base.mean()
    expected = [(m / b + 0.2) / ((m + 0.2) / b) for b in BUDGETS[1:]]  # measured / (E_1 * 1 / b)
    np.testing.assert_allclose([r.ratio for r in biased[1:]], expected, rtol=1e-12)
    np.testing.assert_allclose([r.predicted for r in biased[1:]], [(m + 0.2) / b for b in BUDGETS[1:]], rtol=1e-12)
    assert all(r.excludes_one and r.low > 1 for r in biased[1:])


# ----------------------------------------------------------------- toy scenes


def _toy_sets(alg: str, size: int = 16, n: int = 32, spps=(1, 4, 16)):
    return [[render(alg, width=size, height=size, spp=s, seed=10_000 * s + k) for k in range(n)] for s in spps]


@pytest.mark.parametrize("alg", ["pt", "is"])
def test_toy_unbiased_rate_is_one(alg):
    c = convergence(_toy_sets(alg), reference=reference(16, 16), budgets=[1, 4, 16], n_boot=500, workers=1)
    assert isinstance(c, Convergence)
    assert c.beta.low <= 1.0 <= c.beta.high, c.rate_verdict
    assert c.p_rate_one > 0.05
    if alg == "is":  # pt's smallest set (1 spp, 16 x 16) misses most fireflies: its ratios are measured in benchmarks/
        assert all(s.ratio_low <= 1.0 <= s.ratio_high for s in c.sets[1:])
    assert [b.band for b in c.bands] == ["low", "mid", "high"]
    assert c.self_convergence is not None and c.bias2.low <= 0 <= c.bias2.high


def test_toy_clamp_converges_slower_and_levels_off():
    c = convergence(_toy_sets("pt-clamp"), reference=reference(16, 16), budgets=[1, 4, 16], n_boot=500, workers=1)
    assert c.beta.high < 1.0 and c.p_rate_one < 0.01
    assert c.bias2.low > 0 and c.self_convergence.verdict == "levels off at b^2"
    assert c.sets[-1].ratio_low > 1.0
    assert any("proxy prediction fails" in m for m in c.messages)


def test_mitsuba_path_spp1_to_64_rate_and_proxy_cover_one():
    sets = [FIXTURES / f"cbox_path_spp{k}" for k in (1, 4, 16, 64)]
    c = convergence(sets, reference=FIXTURES / "cbox_path_spp1" / "reference.exr", n_boot=1000, workers=1)
    assert c.budget_axis == "spp" and list(c.budgets) == [1, 4, 16, 64]
    assert c.beta.low <= 1.0 <= c.beta.high
    for s in c.sets[1:]:
        assert s.ratio_low <= 1.0 <= s.ratio_high
    assert all(s.time_s is not None and s.efficiency > 0 for s in c.sets)
    t = convergence(sets, budget="time", n_boot=200, self_check=False, workers=1)
    assert t.budget_axis == "time" and np.all(np.diff(t.budgets) > 0)


# ----------------------------------------------------------------- inputs


def test_saved_analysis_matches_render_folder(tmp_path):
    sets = [FIXTURES / f"cbox_path_spp{k}" for k in (1, 4)]
    saved = ese.analyze(sets[1], workers=1)  # time-normalised by default: convergence undoes it
    assert saved.options["time_normalized"]
    saved.save(tmp_path / "a4", plots=False, report=False)
    a = convergence(sets, n_boot=200, self_check=False, workers=1)
    b = convergence([sets[0], tmp_path / "a4"], n_boot=200, self_check=False, workers=1)
    assert b.sets[1].expected_mse == pytest.approx(a.sets[1].expected_mse, rel=1e-6)
    assert b.beta.value == pytest.approx(a.beta.value, rel=1e-6)


def test_bad_inputs_raise_one_line():
    ref = reference(8, 8)
    one = [[render("is", width=8, height=8, spp=1, seed=k) for k in range(8)]]
    with pytest.raises(InputError, match="2 or more budgets"):
        convergence(one, reference=ref, budgets=[1])
    with pytest.raises(InputError, match="no spp or time"):
        convergence(one * 2, reference=ref)
    with pytest.raises(InputError, match="different budgets"):
        convergence(one * 2, reference=ref, budgets=[4, 4])
    with pytest.raises(InputError, match="no reference"):
        convergence(one * 2, budgets=[1, 2])
    small = [[render("is", width=4, height=8, spp=1, seed=k) for k in range(8)]]
    with pytest.raises(InputError, match="wrong size"):
        convergence([one[0], small[0]], reference=ref, budgets=[1, 2])


# ----------------------------------------------------------------- outputs


def test_json_csv_keys_and_plot(tmp_path):
    c = convergence(_toy_sets("is", size=8, n=16), reference=reference(8, 8), budgets=[1, 4, 16], n_boot=200, workers=1)
    out = c.save(tmp_path / "conv")
    d = json.loads((out / "convergence.json").read_text())
    assert set(d["beta"]) >= {"value", "low", "high", "confidence", "method"}
    assert "bootstrap" in d["beta"]["method"] and d["beta"]["confidence"] == 0.95
    assert isinstance(d["p_rate_one"], float) and d["budget_axis"] == "budget"
    assert set(d["bias2"]) >= {"value", "low", "high"}
    assert [set(b) >= {"band", "beta", "low", "high"} for b in d["bands"]] == [True] * 3
    keys = {"path", "budget", "n", "expected_mse", "low", "high", "predicted", "ratio", "ratio_low", "ratio_high"}
    assert all(set(s) >= keys for s in d["sets"]) and len(d["sets"]) == 3
    assert d["sets"][0]["ratio"] is None and d["sets"][1]["ratio"] > 0
    table = pd.read_csv(out / "convergence.csv")
    assert len(table) == 3 and set(table.columns) >= keys | {"spp", "time_s", "efficiency"}
    assert (out / "convergence.png").stat().st_size > 10_000
    # attributes carry the same names
    assert c.beta.value == d["beta"]["value"] and c.sets[1].ratio == d["sets"][1]["ratio"] and c.bias2.value == d["bias2"]["value"]


def test_lazy_top_level_names():
    # the package ese_toolkit.rates is callable as the function
    assert ese.Convergence is Convergence and ese.convergence is convergence
    assert "convergence" in ese.__all__ and "Convergence" in ese.__all__
    sets = _toy_sets("is", size=8, n=8, spps=(1, 4))
    c = ese.convergence(sets, reference=reference(8, 8), budgets=[1, 4], n_boot=100, self_check=False, workers=1)
    assert isinstance(c, Convergence)


def test_saved_result_round_trips(tmp_path):
    from ese_toolkit.rates import load_convergence

    c = convergence(_toy_sets("pt-clamp", size=8, n=16), reference=reference(8, 8), budgets=[1, 4, 16], n_boot=200, workers=1, label="clamp")
    back = load_convergence(c.save(tmp_path / "c", plots=False))
    from ese_toolkit._json import jsonable

    assert jsonable(back.to_dict()) == json.loads((tmp_path / "c" / "convergence.json").read_text())
    assert back.beta.value == c.beta.value and back.sets == c.sets and back.bands[-1].hi == np.inf
    assert back.self_convergence.verdict == c.self_convergence.verdict and back.messages == c.messages
    with pytest.raises(InputError, match="no convergence.json"):
        load_convergence(tmp_path)
