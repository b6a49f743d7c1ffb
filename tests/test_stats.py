import numpy as np
import pytest

from ese_toolkit.errors import InputError
from ese_toolkit.stats import INTERVAL_METHODS, Moments, expected_mse_interval, mean_interval


@pytest.mark.parametrize("shape", [(), (3,), (5, 7, 3)])
@pytest.mark.parametrize("split", [1, 4, 9])
def test_moments_merge_equals_one_pass(rng, shape, split):
    xs = rng.normal(3.0, 2.0, (13, *shape))
    a, b, whole = Moments(), Moments(), Moments()
    for x in xs[:split]:
        a.add(x)
    for x in xs[split:]:
        b.add(x)
    for x in xs:
        whole.add(x)
    a.merge(b)
    assert a.n == 13
    np.testing.assert_allclose(a.mean, xs.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(a.variance, xs.var(axis=0, ddof=1), rtol=1e-12)
    np.testing.assert_allclose(whole.variance, xs.var(axis=0, ddof=1), rtol=1e-12)


def test_moments_merge_empty_and_roundtrip(rng):
    a = Moments()
    b = Moments()
    b.add(rng.normal(size=4))
    b.add(rng.normal(size=4))
    a.merge(b)
    c = Moments.from_dict(a.to_dict())
    np.testing.assert_array_equal(c.mean, b.mean)
    assert c.n == 2
    with pytest.raises(ValueError, match="shape"):
        a.add(np.zeros(5))


def _coverage(gen, mu, n, trials, method, seed):
    rng = np.random.default_rng(seed)
    hits = 0
    for t in range(trials):
        iv = mean_interval(gen(rng, n), method=method, seed=t)
        hits += iv.low <= mu <= iv.high
    return hits / trials


@pytest.mark.parametrize(
    "label, gen, mu",
    [
        ("light: gamma(4)", lambda r, n: r.gamma(4.0, 1.0, n), 4.0),
        ("heavy: lognormal(0, 1)", lambda r, n: r.lognormal(0.0, 1.0, n), float(np.exp(0.5))),
        ("heavy: Pareto(3)", lambda r, n: r.pareto(3.0, n) + 1.0, 1.5),
    ],
)
def test_interval_coverage_is_about_95_percent(label, gen, mu):
    # 400 seeded trials: the binomial SE of the coverage is ~0.011.
    cov = _coverage(gen, mu, 80, 400, "bootstrap-t", seed=7)
    assert 0.91 <= cov <= 0.985, f"{label}: coverage {cov}"


def test_normal_interval_matches_t_formula(rng):
    from scipy import stats

    x = rng.normal(size=25)
    iv = mean_interval(x, method="normal")
    half = stats.t.ppf(0.975, 24) * x.std(ddof=1) / 5
    assert iv.low == pytest.approx(x.mean() - half)
    assert iv.high == pytest.approx(x.mean() + half)
    assert "normal" in iv.method


@pytest.mark.parametrize("method", list(INTERVAL_METHODS))
def test_every_method_brackets_the_mean_and_is_named(rng, method):
    x = rng.exponential(2.0, 60)
    iv = expected_mse_interval(x, method=method)
    assert iv.low < iv.value < iv.high
    assert iv.value == pytest.approx(x.mean())
    assert iv.method and iv.n == 60 and iv.confidence == 0.95


def test_small_n_and_dominated_sums_are_flagged(rng):
    iv = expected_mse_interval(rng.exponential(1.0, 5))
    assert not iv.reliable and "N=5" in iv.note
    x = np.r_[np.ones(30), 500.0]
    iv = expected_mse_interval(x)
    assert not iv.reliable and "heavy-tailed" in iv.note


@pytest.mark.parametrize("bad", [[1.0], [1.0, np.nan], [-1.0, 2.0]])
def test_bad_values_raise(bad):
    with pytest.raises(InputError):
        expected_mse_interval(np.array(bad))


def test_unknown_method_names_the_choices():
    with pytest.raises(ValueError, match="bootstrap-t"):
        mean_interval(np.arange(5.0), method="jackknife")


@pytest.mark.parametrize("split", [0, 3, 10])
def test_third_moment_merge_gives_scipy_skewness(rng, split):
    from scipy import stats

    xs = rng.lognormal(0, 0.8, (23, 4, 5))
    a, b = Moments(third=True), Moments(third=True)
    for x in xs[:split]:
        a.add(x)
    for x in xs[split:]:
        b.add(x)
    a.merge(b)
    np.testing.assert_allclose(a.skewness, stats.skew(xs, axis=0, bias=False), rtol=1e-10)
    np.testing.assert_allclose(a.variance, xs.var(axis=0, ddof=1), rtol=1e-12)
    c = Moments.from_dict(a.to_dict())
    np.testing.assert_allclose(c.skewness, a.skewness)
