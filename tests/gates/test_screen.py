"""The skewness screen's rules on rare bright tails that most renders miss (issue 21: "missed tails").

The scene: a dim region (rows 0-14) and, from row 15 down, a region where
one pixel in three has a rare bright path (probability 0.01 per render,
value 5: mean 0.05). 32 renders miss a given pixel's path with chance
0.72, and then its t is about -5.7, past the pixel level's z of 4.9. The
16 x 16 blocks of the top row hold only row 15 of the bright region: when
their 5 or so tail pixels all missed (chance 0.19 for 5), the block-pooled
skewness sees nothing and the missed pixels are t-tested. Their neighbours
across the block edge did catch the same kind of path.
"""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit.errors import InputError
from ese_toolkit.gates import check
from ese_toolkit.gates import pixel_moments
from ese_toolkit.gates.screen import (
    DEFAULT_RULE,
    SKEW_RULES,
    neighbourhood_tail,
    normal_skewness_max,
    pooled_skewness,
    skew_testable,
)

N, H, W = 32, 32, 32
P, V, SIGMA = 0.01, 5.0, 0.05


def _tail_set(seed: int, *, dark_rows: int = 0, dark: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``N`` renders, the exact reference and the tail-pixel mask; ``dark_rows`` rows scaled by ``1 - dark``."""
    rng = np.random.default_rng(seed)
    tails = np.zeros((H, W), bool)
    tails[15:] = rng.random((H - 15, W)) < 1 / 3
    x = rng.normal(1.0, SIGMA, (N, H, W)) + np.where(tails & (rng.random((N, H, W)) < P), V, 0.0)
    ref = 1.0 + np.where(tails, V * P, 0.0)
    if dark_rows:
        x[:, :dark_rows] *= 1.0 - dark
    return x, ref, tails


def _verdicts(rule: str, seeds: range, **kw) -> list[str]:
    return [check(*_tail_set(s, **kw)[:2], screen=rule).verdict for s in seeds]


def test_missed_tail_false_alarms_with_the_pooled_screen_and_not_with_the_tail_bound():
    seeds = range(20)
    old = _verdicts("pooled", seeds)
    new = _verdicts("pooled+tail", seeds)
    assert old.count("biased") >= 5  # measured 8/20 (14/40): the block-pooled screen lets missed pixels through
    assert new.count("biased") == 0
    assert DEFAULT_RULE == "pooled+tail" and set(SKEW_RULES) == {"pooled", "pooled+tail"}


def test_the_tail_bound_marks_the_missed_pixels_untestable():
    # seed 3: a top-row block whose tail pixels all missed; the pooled estimate calls them testable
    for seed in range(20):
        x, ref, tails = _tail_set(seed)
        pm = pixel_moments(x, skewness=True)
        v, g = pm.variance, pm.skewness
        kw = dict(n=N, pixel_variance=v, pixel_skewness=g)
        missed = tails[:, :, None] & ~(x > 5).any(axis=0)[:, :, None]
        old_ok = skew_testable(pooled_skewness(v, g, rule="pooled", **kw), N, 4.9) & missed
        if old_ok.any():
            new = pooled_skewness(v, g, **kw)
            assert not np.any(skew_testable(new, N, 4.9) & missed)
            assert np.all(new[old_ok] > 1.0)  # a neighbour's own tail, near sqrt(N), less its noise level
            return
    pytest.fail("no set where the pooled screen let a missed tail pixel through")


def test_power_on_a_real_bias_beside_the_tails():
    # rows 0-7 3% dark: 2 x 2 tiles there (t about 6.8) are away from every tail and stay testable
    v = _verdicts("pooled+tail", range(20), dark_rows=8, dark=0.03)
    assert v.count("biased") >= 19


def test_the_tail_bound_leaves_gaussian_noise_testable():
    rng = np.random.default_rng(5)
    x = rng.normal(1.0, 0.1, (N, H, W))
    pm = pixel_moments(x, skewness=True)
    t = neighbourhood_tail(pm.variance, pm.skewness, n=N)
    assert np.mean(t > 0) <= 0.05  # TAIL_Q = 1% per window; overlapping windows share their maxima
    r = check(x, np.ones((H, W)), screen="pooled+tail")
    assert r.verdict == "unbiased" and r.levels[0].n_tested >= 0.95 * H * W


def test_the_tail_bound_by_hand():
    # one element with own skewness 5 in a 3 x 3 window (pool 2, k 1: r = 1), less the normal maximum of 9
    v = np.ones((5, 5, 1))
    g = np.zeros((5, 5, 1))
    g[2, 2] = 5.0
    t = neighbourhood_tail(v, g, n=32, pool=2)
    np.testing.assert_allclose(t[1:4, 1:4, 0], 5.0 - normal_skewness_max(32, 9))
    assert np.all(t[0, :, 0] == 0) and np.all(t[:, 4, 0] == 0)
    v[2, 2] = 0.0  # zero-variance elements never count, whatever their skewness
    assert np.all(neighbourhood_tail(v, g, n=32, pool=2) == 0)


def test_normal_skewness_max_is_calibrated():
    # the largest |G1| of m normal samples of n exceeds it with chance TAIL_Q (D'Agostino's transform), by simulation
    from scipy import stats

    rng = np.random.default_rng(11)
    for n, m in ((16, 9), (32, 81), (64, 25)):
        x = rng.normal(size=(2000, m, n))
        big = np.abs(stats.skew(x, axis=2, bias=False)).max(axis=1) > normal_skewness_max(n, m)
        assert 0.004 <= big.mean() <= 0.02  # 1% +- 2.5 binomial standard errors
    assert normal_skewness_max(5, 9) == pytest.approx(np.sqrt(5))  # below n = 8: never fires


def test_unknown_rule_is_refused():
    with pytest.raises(InputError, match="screen"):
        check(np.ones((4, 8, 8)) + np.arange(4)[:, None, None], np.ones((8, 8)), screen="max-t")
    with pytest.raises(ValueError, match="rule must be one of"):
        pooled_skewness(np.ones((2, 2, 1)), np.zeros((2, 2, 1)), n=8, rule="nope")
