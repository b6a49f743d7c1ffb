"""The poster's error-expectation experiment against its closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ese_toolkit.experiments import TOY_EPSILON, TOY_EXACT, TOY_VARIANCE, error_expectation


@pytest.fixture(scope="module")
def curves():
    return error_expectation()  # n_max = 1e7, 20 per decade, 5 pixels: ~2 s


def test_constants_are_the_closed_forms():
    assert TOY_EXACT == pytest.approx(9.21044036697652, rel=1e-14)
    assert TOY_VARIANCE == pytest.approx(9914.1679, abs=1e-4)
    # independent check by quadrature of E[f^2] - I^2
    from scipy import integrate

    m2, _ = integrate.quad(lambda x: 1 / (x + TOY_EPSILON) ** 2, 0, 1, limit=200)
    assert TOY_VARIANCE == pytest.approx(m2 - TOY_EXACT**2, rel=1e-9)


def test_grid_and_closed_form(curves):
    n = curves["N"].to_numpy()
    assert n[0] == 1 and n[-1] == 10**7
    assert (np.diff(n) > 0).all()
    assert len(n) <= 7 * 20 + 1
    np.testing.assert_array_equal(curves["closed_form"].to_numpy(), TOY_VARIANCE / n)
    # at N = 1 the three agree on what a single sample is: traditional == proxy
    assert curves["traditional"].iloc[0] == pytest.approx(curves["proxy"].iloc[0], rel=1e-12)


def test_proxy_follows_closed_form_at_large_n(curves):
    ratio = curves["proxy"] / curves["closed_form"]
    large = curves["N"] >= 10**5
    assert np.abs(ratio[large] - 1).max() < 0.2
    mid = curves["N"] >= 10**3
    assert abs(float(np.log(ratio[mid]).mean())) < 0.2  # on average, in log


def test_traditional_is_noisier_than_proxy(curves):
    sel = curves["N"] >= 10**4
    log_trad = np.log(curves["traditional"][sel] / curves["closed_form"][sel])
    log_proxy = np.log(curves["proxy"][sel] / curves["closed_form"][sel])
    assert log_trad.std() > 3 * log_proxy.std()


def test_proxy_is_the_running_mean_of_squared_errors():
    # An independent, unchunked computation for a small case.
    df = error_expectation(n_max=500, per_decade=10, pixels=3, seed=4)
    x = np.random.default_rng(4).random((500, 3)).T
    d = 1 / (x + TOY_EPSILON) - TOY_EXACT
    n = df["N"].to_numpy()
    trad = np.array([np.mean(d[:, :k].mean(axis=1) ** 2) for k in n])
    proxy = np.array([np.mean((d[:, :k] ** 2).mean(axis=1)) / k for k in n])
    np.testing.assert_allclose(df["traditional"], trad, rtol=1e-9)
    np.testing.assert_allclose(df["proxy"], proxy, rtol=1e-9)


def test_chunking_does_not_change_the_result(monkeypatch):
    from ese_toolkit import experiments

    a = error_expectation(n_max=5000, per_decade=7, seed=2)
    monkeypatch.setattr(experiments, "_CHUNK", 333)
    b = error_expectation(n_max=5000, per_decade=7, seed=2)
    np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), rtol=1e-10)


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_max"):
        error_expectation(n_max=0)
    with pytest.raises(ValueError, match="pixels"):
        error_expectation(pixels=0)
    with pytest.raises(ValueError, match="seed"):
        error_expectation(seed=-3)
    assert math.isfinite(error_expectation(n_max=1)["proxy"].iloc[0])
