"""The independence check: calibration on independent renderer-like noise, power on repeated seeds, duplicates."""

import math

import numpy as np
import pytest

from ese_toolkit.independence import RULE, Independence, independence, mark_interval, pair_sq_diffs, pixel_digest
from ese_toolkit.stats import Interval

W = np.array([0.212671, 0.715160, 0.072169])


def _skewed(rng, n, size=16):
    """Zero-inflated lognormal with rare fireflies (renderer-like), mean about 1."""
    x = rng.lognormal(0.0, 1.0, (n, size, size)) / np.exp(0.5)
    x *= rng.random((n, size, size)) > 0.3
    x /= 0.7
    return np.where(rng.random((n, size, size)) < 1e-3, x * 200.0, x).astype(np.float32)


def _toy(seed, n, size=16):
    from ese_toolkit.render.toy import reference, render

    rs = np.stack([render("pt", width=size, height=size, spp=2, seed=seed * 100 + k) @ W for k in range(n)])
    return rs.astype(np.float32), reference(size, size) @ W


def _check(renders, ref):
    e = renders.astype(np.float64) - ref
    pairs = np.array([(i, i + 1) for i in range(len(e) - 1)])
    return independence([pixel_digest(r) for r in renders], pairs, pair_sq_diffs(e, pairs), float(e.var(axis=0, ddof=1).sum()),
                        files=[f"r{i:02d}.exr" for i in range(len(e))])


@pytest.mark.parametrize("source", ["skewed", "toy"])
def test_calibration_no_false_warnings_on_independent_sets(source):
    warned, rhos = 0, []
    for s in range(60):
        if source == "skewed":
            rs, ref = _skewed(np.random.default_rng(s), 20), np.ones((16, 16))
        else:
            rs, ref = _toy(s, 20)
        res = _check(rs, ref)
        warned += not res.independent
        rhos.append(res.rho)
    assert warned == 0  # the measured rate over 200 sets is 0 (docs/inputs.md); 60 here keep CI fast
    assert abs(np.mean(rhos)) < 0.01  # about 0 for independent renders


def test_power_pairs_of_seeds_near_copies():
    """Every second render repeats the seed of the one before, as a near copy (no digest matches): rho ~ 0.5."""
    hit = 0
    for s in range(20):
        rs, ref = _toy(50 + s, 30, size=32)
        rs[1::2] = rs[0::2] * np.float32(1 + 1e-6)
        res = _check(rs, ref)
        assert not res.duplicates and 0.3 < res.rho < 0.7
        hit += not res.independent
    assert hit >= 16  # measured 18/20; the over-pairs se is conservative (docs/inputs.md: power table)


def test_se_is_conservative_on_fireflies():
    zs = [(lambda r: r.rho / r.rho_se)(_check(_skewed(np.random.default_rng(500 + s), 30, size=32), np.ones((32, 32)))) for s in range(20)]
    assert np.std(zs) < 0.6 and max(zs) < RULE["z"]


def test_bit_identical_renders_named_and_rho_one():
    rs = np.repeat(_skewed(np.random.default_rng(7), 1), 12, axis=0)
    res = _check(rs, np.ones((16, 16)))
    assert not res.independent and res.rho == 1.0 and res.n_duplicates == 11
    assert res.duplicates == (tuple(f"r{i:02d}.exr" for i in range(12)),)
    assert "r00.exr" in res.message and "same seed" in res.message
    d = res.to_dict()
    assert d["independent"] is False and d["duplicate_groups"][0][0] == "r00.exr" and d["rule"] == RULE


def test_some_duplicates_named():
    rs = _skewed(np.random.default_rng(8), 10)
    rs[7] = rs[3]
    res = _check(rs, np.ones((16, 16)))
    assert res.duplicates == (("r03.exr", "r07.exr"),) and not res.independent
    assert "r03.exr = r07.exr" in res.message


def test_bias_cancels():
    rs, ref = _toy(3, 20)
    a, b = _check(rs, ref), _check(rs, ref * 0.7)
    assert a.rho == pytest.approx(b.rho, abs=1e-9) and a.independent and b.independent


def test_rho_estimates_a_known_correlation():
    """Pairs of renders with error correlation 0.6 (pairs (0,1), (2,3), ...), measured on those pairs."""
    rng = np.random.default_rng(9)
    n, rho = 40, 0.6
    x = rng.normal(size=(n, 32, 32))
    x[1::2] = rho * x[0::2] + math.sqrt(1 - rho**2) * x[1::2]
    e = x
    pairs = np.array([(i, i + 1) for i in range(0, n, 2)])
    v = float(e.var(axis=0, ddof=1).sum())
    res = independence([pixel_digest(r) for r in e], pairs, pair_sq_diffs(e, pairs), v)
    assert res.rho == pytest.approx(rho, abs=4 * res.rho_se) and res.rho_se < 0.05 and not res.independent


def test_mark_interval_and_validation():
    iv = Interval(1.0, 0.9, 1.1, 0.95, "bootstrap-t", 30)
    ok = Independence(30, (), 0.0, 0.01, 29, True, "fine", "")
    bad = Independence(30, (("a", "b"),), 1.0, 0.0, 29, False, "renders are not independent (same seed?)", "")
    assert mark_interval(iv, ok) is iv
    m = mark_interval(iv, bad)
    assert not m.reliable and "same seed" in m.note and (m.low, m.high) == (0.9, 1.1)
    with pytest.raises(ValueError, match="one value per pair"):
        independence(["a", "b"], [[0, 1]], [1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match="error_variance_sum"):
        independence(["a", "b"], [[0, 1]], [1.0], -1.0)
    r = independence(["a"], np.zeros((0, 2)), [], 0.0)
    assert math.isnan(r.rho) and r.independent and r.to_dict()["rho"] is None


def test_apply_independence_records_marks_and_warns():
    from types import SimpleNamespace

    from ese_toolkit.independence import INCONCLUSIVE, IndependenceWarning, apply_independence

    rs = np.repeat(_skewed(np.random.default_rng(21), 1), 5, axis=0)
    e = rs.astype(np.float64) - 1.0
    pairs = np.array([(i, i + 1) for i in range(4)])
    a = SimpleNamespace(digests=[pixel_digest(r) for r in rs], pair_index=pairs, pair_sq_diff=pair_sq_diffs(e, pairs),
                        error_variance_sum=float(e.var(axis=0, ddof=1).sum()), files=[f"f{i}" for i in range(5)], options={},
                        expected_mse=Interval(0.5, 0.5, 0.5, 0.95, "bootstrap-t", 5))
    with pytest.warns(IndependenceWarning, match="f0 = f1"):
        res = apply_independence(a)
    assert not res.independent and not a.expected_mse.reliable and a.options["independence"]["independent"] is False
    assert "same seed" in INCONCLUSIVE
    old = SimpleNamespace(files=["a"], options={}, expected_mse=None)  # a saved analysis without the streamed data
    assert apply_independence(old) is None and "independence" not in old.options
