import numpy as np
import pytest

from ese_toolkit.ensemble import band_edges, band_indices, ensemble_bands


@pytest.mark.parametrize("n", [1, 7, 10, 99, 100, 4000])
def test_band_indices_use_integer_floor(n, rng):
    mse = rng.exponential(size=n)
    bands = band_indices(mse)
    order = np.argsort(mse, kind="stable")
    edges = band_edges()
    for (lo, hi), idx in zip(edges, bands):
        np.testing.assert_array_equal(idx, order[int(lo) * n // 100 : int(hi) * n // 100])
    assert sum(b.size for b in bands) == n


def test_stable_sort_on_ties():
    bands = band_indices(np.array([1.0, 1.0, 1.0, 1.0]), borders=(50,))
    assert [b.tolist() for b in bands] == [[0, 1], [2, 3]]


def test_fireflies_lift_the_top_band_flat(rng):
    n, k = 200, 33
    radial = np.ones((n, k)) + 0.01 * rng.normal(size=(n, k))
    hot = rng.choice(n, 20, replace=False)  # 10% of renders with a firefly: flat extra power
    radial[hot] += 50.0
    mse = radial.mean(axis=1)
    df = ensemble_bands(mse, radial, np.linspace(0, 0.5, k))
    top = df[df.band == "90-100"].power.to_numpy()
    rest = df[df.band == "80-90"].power.to_numpy()
    assert np.all(top > 40) and np.all(rest < 1.1)
    assert np.ptp(top) / top.mean() < 0.01  # flat across frequency
    mean = df[df.band == "mean"].power.to_numpy()
    np.testing.assert_allclose(mean, radial.mean(axis=0))


def test_empty_band_is_nan_with_zero_count():
    df = ensemble_bands(np.arange(3.0), np.ones((3, 2)), np.array([0.0, 0.5]))
    b = df[df.band == "0-10"]
    assert (b.n == 0).all() and b.power.isna().all()


def test_bad_borders():
    with pytest.raises(ValueError, match="increasing"):
        band_indices(np.arange(5.0), borders=(50, 20))
    with pytest.raises(ValueError):
        band_indices(np.arange(5.0), borders=(0, 100))
