"""Issue 21: the headline E[MSE] is raw; E[MSE] x mean time (MSE·s) has its own name, estimator and interval."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis.efficiency import MSE_TIME_UNIT, efficiency, mse_x_mean_time
from ese_toolkit.errors import InputError
from ese_toolkit.io import write_exr
from ese_toolkit.stats import expected_mse_interval

W = np.array([0.212671, 0.715160, 0.072169])


def _folder(root, rng, n=20, shape=(10, 12, 3), ref=None):
    """Renders of varying noise with times in their names; returns (folder, raw per-render MSE, times)."""
    (root / "renders").mkdir(parents=True)
    if ref is None:
        ref = rng.uniform(0.2, 1.0, shape).astype(np.float32).astype(np.float64)
    write_exr(root / "reference.exr", ref)
    mse, times = [], []
    for i in range(n):
        img = (ref + rng.normal(0.0, rng.uniform(0.05, 0.3), shape)).astype(np.float32).astype(np.float64)
        t = round(float(rng.uniform(0.1, 0.6)), 3)
        write_exr(root / "renders" / f"r{i:02d}_sampleBudget_4_timeBudget_{t}.exr", img)
        mse.append(np.mean((img @ W - ref @ W) ** 2))
        times.append(t)
    return root, np.array(mse), np.array(times)


@pytest.fixture(scope="module")
def timed(tmp_path_factory):
    root, mse, times = _folder(tmp_path_factory.mktemp("eff") / "set", np.random.default_rng(5))
    return root, mse, times, ese.analyze(root, workers=1, examples=False, warn=False)


def test_analysis_headline_is_numpy_mse_and_mse_x_mean_time_is_its_product(timed):
    root, mse, times, a = timed
    assert a.options["time_normalized"]  # spectra time-normalised by default (times known) ...
    np.testing.assert_allclose(a.mse, mse, rtol=1e-10)  # ... the MSE is not
    assert a.expected_mse.value == pytest.approx(mse.mean(), rel=1e-10)
    assert a.rmse == pytest.approx(np.sqrt(mse.mean()), rel=1e-10)
    assert a.rmse_sd == pytest.approx(np.std(np.sqrt(mse), ddof=1), rel=1e-9)
    assert a.mse_x_mean_time.value == pytest.approx(mse.mean() * times.mean(), rel=1e-10)
    assert a.efficiency == pytest.approx(1.0 / (mse.mean() * times.mean()), rel=1e-10)
    assert a.spectrum_scale == pytest.approx(times.mean(), rel=1e-12)
    plain = ese.analyze(root, workers=1, examples=False, warn=False, time_normalize=False)
    np.testing.assert_allclose(plain.mse, a.mse, rtol=1e-12)
    np.testing.assert_allclose(a.radial, plain.radial * times.mean(), rtol=1e-12)
    np.testing.assert_allclose(a.sdpp_image, plain.sdpp_image * np.sqrt(times.mean()), rtol=1e-12)
    assert plain.mse_x_mean_time.value == pytest.approx(a.mse_x_mean_time.value, rel=1e-12)  # the figure does not depend on the spectra option


def test_mse_x_mean_time_interval_covers_and_the_scaled_mse_interval_does_not():
    """Coverage over 300 seeded sets: times with a 40 % spread, MSE nearly constant (the case where time noise dominates).

    The delta-method interval over (MSE, time) pairs holds its 95 %; the E[MSE] interval scaled by the mean
    time, which ignores the times' noise, covers far less.
    """
    rng = np.random.default_rng(2026)
    n, trials, shape_k = 40, 300, 400.0
    mean_mse, mean_t, cv_t = 0.02, 0.25, 0.4
    sig = np.sqrt(np.log1p(cv_t**2))
    truth = mean_mse * mean_t
    ours = naive = 0
    for _ in range(trials):
        m = rng.gamma(shape_k, mean_mse / shape_k, n)
        t = mean_t * rng.lognormal(-sig**2 / 2, sig, n)
        iv = mse_x_mean_time(m, t, method="bootstrap-t", seed=int(rng.integers(1 << 30)))
        ours += iv.low <= truth <= iv.high
        nv = expected_mse_interval(m).scaled(t.mean())
        naive += nv.low <= truth <= nv.high
    assert 0.91 <= ours / trials <= 0.985, ours / trials
    assert naive / trials < 0.5, naive / trials


def test_mse_x_mean_time_counts_the_covariance_of_mse_and_time():
    """Renders that took longer have less error: the pairs' negative covariance narrows the product's spread."""
    rng = np.random.default_rng(3)
    t = rng.uniform(0.1, 1.0, 200)
    m = 0.01 / t * rng.gamma(50, 1 / 50, 200)  # MSE ~ 1/t
    paired = mse_x_mean_time(m, t, method="normal")
    shuffled = mse_x_mean_time(m, rng.permutation(t), method="normal")
    assert paired.value == pytest.approx(shuffled.value, rel=1e-12) == pytest.approx(m.mean() * t.mean(), rel=1e-12)
    assert (paired.high - paired.low) < 0.8 * (shuffled.high - shuffled.low)
    eff, lo, hi = efficiency(paired)
    assert eff == pytest.approx(1 / paired.value) and lo == pytest.approx(1 / paired.high) and hi == pytest.approx(1 / paired.low)
    assert "delta-method" in paired.method and MSE_TIME_UNIT == "MSE\u00b7s"


@pytest.mark.parametrize("bad, match", [
    (([0.1, 0.2], [1.0]), "one value per render"),
    (([0.1], [1.0]), "at least 2"),
    (([0.1, -0.2], [1.0, 1.0]), "non-negative"),
    (([0.1, 0.2], [1.0, np.nan]), "time must be known"),
    (([0.1, 0.2], [1.0, 0.0]), "time must be known"),
])
def test_mse_x_mean_time_refuses_bad_input(bad, match):
    with pytest.raises(InputError, match=match):
        mse_x_mean_time(*bad)


def test_no_times_no_mse_x_mean_time(tmp_path):
    rng = np.random.default_rng(0)
    a = ese.analyze([rng.normal(1, 0.5, (8, 8)) for _ in range(10)], np.ones((8, 8)), workers=1, examples=False, warn=False)
    assert a.mse_x_mean_time is None and a.efficiency is None and not a.options["time_normalized"]
    s = a.summary()
    assert "mse_x_mean_time" not in s and "efficiency" not in s and s["units"]["radial"] == "error power"


def _make_old(out, scale):
    """Rewrite a saved analysis the way the toolkit saved it before the headline was raw (MSE numbers x time_scale)."""
    s = json.loads((out / "summary.json").read_text())
    for k in ("value", "low", "high"):
        s["expected_mse"][k] *= scale
    s["rmse"] *= np.sqrt(scale)
    s["rmse_sd"] *= np.sqrt(scale)
    for k in ("mse_x_mean_time", "mse_x_mean_time_unit", "efficiency", "efficiency_interval", "efficiency_unit", "units"):
        s.pop(k, None)
    (out / "summary.json").write_text(json.dumps(s))
    o = json.loads((out / "options.json").read_text())
    o.pop("raw_mse")
    o.pop("time_normalization")
    (out / "options.json").write_text(json.dumps(o))
    t = pd.read_csv(out / "renders.csv").drop(columns=["mse_x_mean_time"])
    t["mse"] *= scale
    t["rmse"] = np.sqrt(t["mse"])
    t.to_csv(out / "renders.csv", index=False)


def test_old_saved_time_normalised_analysis_loads_as_raw(timed, tmp_path):
    root, mse, times, a = timed
    new = a.save(tmp_path / "new", plots=False, report=False)
    back = ese.load(new)
    np.testing.assert_allclose(back.mse, mse, rtol=1e-10)
    assert back.mse_x_mean_time.value == pytest.approx(a.mse_x_mean_time.value, rel=1e-10)
    old = a.save(tmp_path / "old", plots=False, report=False)
    _make_old(old, a.options["time_scale"])
    assert pd.read_csv(old / "renders.csv")["mse"].mean() == pytest.approx(mse.mean() * times.mean(), rel=1e-9)  # what old files held
    was = ese.load(old)
    np.testing.assert_allclose(was.mse, mse, rtol=1e-9)
    assert was.expected_mse.value == pytest.approx(mse.mean(), rel=1e-9)
    assert was.expected_mse.low == pytest.approx(a.expected_mse.low, rel=1e-9)
    assert was.rmse == pytest.approx(np.sqrt(mse.mean()), rel=1e-9) and was.rmse_sd == pytest.approx(a.rmse_sd, rel=1e-9)
    np.testing.assert_allclose(was.radial, a.radial, rtol=1e-12)  # the spectra stay time-normalised, as labelled
    assert was.options["time_normalized"] and was.options["raw_mse"]
    assert f"RMSE: {np.sqrt(mse.mean()):.3g}" in was.caption
    # saved again, it is a new-format analysis: loading it twice does not divide twice
    again = ese.load(was.save(tmp_path / "again", plots=False, report=False))
    np.testing.assert_allclose(again.mse, mse, rtol=1e-9)


def test_old_saved_analysis_without_time_scale_is_refused(timed, tmp_path):
    old = timed[3].save(tmp_path / "old", plots=False, report=False)
    _make_old(old, timed[3].options["time_scale"])
    o = json.loads((old / "options.json").read_text())
    o.pop("time_scale")
    (old / "options.json").write_text(json.dumps(o))
    s = json.loads((old / "summary.json").read_text())
    s["provenance"].pop("time_scale")
    (old / "summary.json").write_text(json.dumps(s))
    with pytest.raises(InputError, match="records no time_scale"):
        ese.load(old)


def test_compare_of_an_old_saved_analysis_uses_its_raw_mse(timed, tmp_path):
    from ese_toolkit.gates.compare import compare

    root, mse, times, a = timed
    other, _, _ = _folder(tmp_path / "other", np.random.default_rng(6), ref=ese.io.read_image(root / "reference.exr").pixels.astype(np.float64))
    old = a.save(tmp_path / "old", plots=False, report=False)
    _make_old(old, a.options["time_scale"])
    from_renders = compare(root, other, equal_time=False, workers=1, n_boot=400)
    from_old = compare(old, other, equal_time=False, workers=1, n_boot=400)
    assert from_old.ratio == pytest.approx(from_renders.ratio, rel=1e-6)


def test_mse_x_mean_time_is_unreliable_when_the_renders_are_not_independent(tmp_path):
    import shutil

    root, _, _ = _folder(tmp_path / "dup", np.random.default_rng(8), n=12)
    first = sorted((root / "renders").glob("*.exr"))[0]
    for i in range(4):  # the same render again under other names (same seed): the independence check marks E[MSE]
        shutil.copy(first, root / "renders" / f"z{i}_sampleBudget_4_timeBudget_0.{i + 2}.exr")
    a = ese.analyze(root, workers=1, examples=False, warn=False)
    assert a.options["independence"]["independent"] is False and not a.expected_mse.reliable
    assert not a.mse_x_mean_time.reliable and "not independent" in a.mse_x_mean_time.note
