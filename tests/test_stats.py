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
    assert iv.heavy_tail_observed and "holds" in iv.note and iv.max_share == pytest.approx(500 / 530)
    d = iv.to_dict()
    assert {"heavy_tail_observed", "max_share", "log_spread", "renders_needed", "reliable", "note"} <= set(d)


def test_skewed_values_need_more_renders(rng):
    iv = expected_mse_interval(rng.lognormal(0.0, 1.5, 40))
    assert not iv.reliable and iv.renders_needed > 40 and "add renders" in iv.note
    iv = expected_mse_interval(rng.gamma(4.0, 1.0, 40))
    assert iv.reliable and iv.renders_needed == 10


def test_log_spread_and_renders_needed():
    from ese_toolkit.stats import log_spread, renders_needed

    r = np.random.default_rng(3)
    for sigma in (0.3, 1.0, 2.0):
        assert log_spread(r.lognormal(0.0, sigma, 20000)) == pytest.approx(sigma, rel=0.05)
    assert log_spread(np.r_[np.zeros(10), np.ones(10)]) == np.inf
    assert np.isnan(log_spread(np.ones(3)))
    assert renders_needed(0.5) == 10 and renders_needed(0.5, method="normal") == 30
    assert renders_needed(1.0) < renders_needed(1.25) < renders_needed(1.5) <= 10**6
    assert renders_needed(np.inf) == 10**6


def _trials(gen, n, trials, seed):
    """Coverage hit, reliable flag and the old tail note over seeded trials."""
    rng = np.random.default_rng(seed)
    out = []
    for t in range(trials):
        x, mu = gen(rng, n)
        iv = mean_interval(x, seed=t)
        out.append((iv.low <= mu <= iv.high, iv.reliable, iv.heavy_tail_observed))
    return np.array(out, dtype=bool)


def test_reliable_flag_coverage_is_not_inverted():
    # lognormal(0, 1.5) at N=20: the old rule (reliable = no render above 25%
    # of the sum) covered 0.67 when "reliable" and 0.98 when not.
    a = _trials(lambda r, n: (r.lognormal(0.0, 1.5, n), float(np.exp(1.125))), 20, 200, seed=11)
    cov, rel, tail = a[:, 0], a[:, 1], a[:, 2]
    assert cov[~tail].mean() < cov[tail].mean() - 0.15  # the observation (kept, renamed) still means "tail in the sample"
    assert rel.mean() <= 0.1  # such values at N=20 are (almost) never called reliable
    # pooled over light and heavy cases, the reliable intervals hold their coverage and the unreliable do not
    gens = [
        lambda r, n: (r.gamma(4.0, 1.0, n), 4.0),
        lambda r, n: (r.lognormal(0.0, 0.5, n), float(np.exp(0.125))),
        lambda r, n: (r.lognormal(0.0, 1.5, n), float(np.exp(1.125))),
        lambda r, n: (r.lognormal(0.0, 2.0, n), float(np.exp(2.0))),
    ]
    pooled = np.vstack([_trials(g, 20, 150, seed=20 + i) for i, g in enumerate(gens)])
    cov, rel = pooled[:, 0], pooled[:, 1]
    assert rel.sum() >= 250 and (~rel).sum() >= 250
    assert cov[rel].mean() >= 0.90  # measured 0.94; binomial SE 0.013
    assert cov[~rel].mean() < cov[rel].mean() - 0.05


def test_bootstrap_t_beats_normal_on_lognormal_mse():
    # 300 seeded trials at N=20 on lognormal(0, 1.25): the t interval undercovers far more (measured 0.91 vs 0.82)
    gen = lambda r, n: (r.lognormal(0.0, 1.25, n), float(np.exp(1.25**2 / 2)))  # noqa: E731
    rng = np.random.default_rng(5)
    hits = {"bootstrap-t": 0, "normal": 0}
    for t in range(300):
        x, mu = gen(rng, 20)
        for m in hits:
            iv = mean_interval(x, method=m, seed=t)
            hits[m] += iv.low <= mu <= iv.high
    assert hits["bootstrap-t"] / 300 >= 0.87
    assert hits["bootstrap-t"] - hits["normal"] >= 15  # at least 5 points of coverage


@pytest.mark.parametrize("method", list(INTERVAL_METHODS))
@pytest.mark.parametrize("x", [[1.0, 2.0], [1.0, 1.0, 5.0], [0.0, 0.0, 0.0, 3.0]])
def test_small_n_is_never_zero_width(method, x):
    iv = mean_interval(np.array(x), method=method)
    assert iv.low < iv.value < iv.high, iv
    assert iv.low >= 0
    assert not iv.reliable


def test_equal_values_give_a_point_and_lower_bound_clamps_at_zero(rng):
    iv = mean_interval(np.full(12, 3.0))
    assert iv.low == iv.high == 3.0
    x = np.r_[np.full(25, 0.01), 40.0]
    for method in INTERVAL_METHODS:
        iv = expected_mse_interval(x, method=method)
        assert iv.low >= 0.0
    # not clamped at min(x): the old clamp kept every bound >= 0.01
    assert expected_mse_interval(x, method="normal").low == 0.0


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


def test_merge_updates_in_place_without_image_sized_temporaries(rng):
    """The chunk merge the main process runs is one C pass: no image-sized numpy temporaries (it used to allocate ~10)."""
    import tracemalloc

    from ese_toolkit.stats import ShiftedMoments

    parts = []
    for lo in (0, 5):
        s = ShiftedMoments(third=True)
        for x in rng.gamma(0.5, 1.0, (5, 512, 512)):
            s.add(x)
        parts.append(s.moments())
    acc = Moments(third=True)
    acc.merge(parts[0])  # the first merge copies
    arrays = (acc.mean, acc.m2, acc.m3)
    before = [a.copy() for a in (parts[1].mean, parts[1].m2, parts[1].m3)]
    tracemalloc.start()
    acc.merge(parts[1])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 0.25 * parts[0].mean.nbytes  # 2 MB arrays; a single temporary would show
    assert all(a is b for a, b in zip(arrays, (acc.mean, acc.m2, acc.m3)))  # updated in place
    for a, b in zip(before, (parts[1].mean, parts[1].m2, parts[1].m3)):
        np.testing.assert_array_equal(a, b)  # the merged-in moments are left as they were
    assert acc.n == 10
