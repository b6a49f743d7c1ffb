"""The bias gate's test stage computed once and in pieces: the same bits as whole, and a staged check (gather once, run at any alpha).

The test stage shares the pixel-level sums between levels, evaluates the t
tail only where the screen lets an element through, judges constant tiles
from the constant pixels alone, and splits large levels into row ranges on
threads (``gates/multiscale.py``). Every one of these must give exactly the
numbers of the plain computation: the pieces are compared bit for bit with
the whole arrays, and p-values with scipy's t distribution.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from ese_toolkit.gates import check
from ese_toolkit.gates import multiscale, threads
from ese_toolkit.gates.check import gather_check, run_check
from ese_toolkit.gates.constant import constant_log_bound, tile_constant_log_bound
from ese_toolkit.gates import levels
from ese_toolkit.gates.levels import LevelInput, row_bounds
from ese_toolkit.gates.pixel import t_test
from ese_toolkit.gates.screen import PixelCumulants, pooled_skewness


def _moments(seed: int, shape=(53, 71, 1)):
    """Variance and skewness maps with zero-variance holes and a few large tails (odd sizes: partial edge blocks)."""
    rng = np.random.default_rng(seed)
    v = rng.gamma(2.0, 0.1, shape)
    v[rng.random(shape) < 0.05] = 0.0
    g = rng.normal(0.0, 0.4, shape)
    g[rng.random(shape) < 0.01] = 5.0
    return v, g


@pytest.mark.parametrize("k", [1, 2, 3, 4, 16, 32])
@pytest.mark.parametrize("rule", ["pooled", "pooled+tail"])
def test_pooled_skewness_in_row_ranges_is_the_whole_level(k, rule):
    pv, pg = _moments(1)
    v, g = _moments(2, shape=(-(-53 // k), -(-71 // k), 1))
    whole = pooled_skewness(v, g, n=24, k=k, pixel_variance=pv, pixel_skewness=pg, rule=rule)
    shared = pooled_skewness(v, g, n=24, k=k, pixels=PixelCumulants(pv, pg), rule=rule)
    assert whole.tobytes() == shared.tobytes()
    b = max(1, 16 // k)
    h = v.shape[0]
    cuts = sorted({0, h, *range(b, h, 2 * b)})
    for a, e in zip(cuts[:-1], cuts[1:]):
        for kw in ({"pixel_variance": pv, "pixel_skewness": pg}, {"pixels": PixelCumulants(pv, pg)}):
            part = pooled_skewness(v, g, n=24, k=k, rule=rule, rows=(a, e), **kw)
            assert part.tobytes() == whole[a:e].tobytes(), (a, e)
    with pytest.raises(ValueError, match="block-aligned"):
        pooled_skewness(v, g, n=24, k=k, rows=(1, h)) if b > 1 else pooled_skewness(v, g, n=24, k=k, rows=(0, h + 1))


def test_t_test_p_only_where_asked_and_as_scipy():
    rng = np.random.default_rng(3)
    mean, var, ref = rng.normal(1, 0.1, (40, 30, 1)), rng.gamma(2, 0.01, (40, 30, 1)), np.ones((40, 30, 1))
    var[:3] = 0.0
    mean[0] = 1.0
    mask = rng.random(mean.shape) < 0.3
    for ref_var, ref_n in ((None, None), (rng.gamma(2, 0.01, mean.shape), 7)):
        t, p, zero, equal = t_test(mean, var, 12, ref, ref_var, ref_n, 1e-6)
        tm, pm, zm, em = t_test(mean, var, 12, ref, ref_var, ref_n, 1e-6, where=mask)
        assert t.tobytes() == tm.tobytes() and (zero == zm).all() and (equal == em).all()
        asked = mask | zero
        assert pm[asked].tobytes() == p[asked].tobytes() and np.isnan(pm[~asked]).all()
        assert (p[zero] == np.where(equal[zero], 1.0, 0.0)).all()
        if ref_var is None:  # an independent computation: scipy's t distribution
            ok = ~zero
            assert np.allclose(p[ok], 2 * stats.t.sf(np.abs(t[ok]), 11), rtol=1e-10, atol=0)


def test_constant_tiles_from_the_constant_pixels_alone():
    rng = np.random.default_rng(4)
    m = rng.gamma(2, 0.5, (37, 45, 1))
    ref = m * rng.choice([1.0, 1.2, 0.7], m.shape)
    v = rng.gamma(2, 0.1, m.shape)
    v[5:20, 3:30] = 0.0  # a constant emitter, partly equal to the reference
    full = constant_log_bound(m, ref, 24, 9.0, tol=1e-4 * np.abs(ref))

    class S:  # the renders' and reference's moments as the gather stage holds them
        moments = dataclasses.make_dataclass("M", ["n", "min_value", "max_value"])(24, 0.0, 9.0)

    S.moments.at_tile = lambda k: (m, v, np.zeros_like(m))
    R = type("R", (), {"runs": None, "max_value": 5.0, "at": lambda self, k: (ref, None, None)})
    sh, notes = multiscale._shared(S, R(), max_value=None, precision=1e-4, screen=True)
    assert notes == ()
    for k in (1, 2, 4, 8):
        const, lsum = tile_constant_log_bound(v > 0, full, k)
        c2, l2 = sh.constant_tiles(k)
        assert (const == c2).all() and lsum.tobytes() == l2.tobytes(), k


def _level(seed: int) -> LevelInput:
    rng = np.random.default_rng(seed)
    v, g = _moments(seed, shape=(70, 90, 1))
    m = 1.0 + rng.normal(0, 0.05, v.shape)
    m[v == 0] = 1.0
    return LevelInput(1, 20, m, v, g, np.ones(v.shape), None, None, v == 0, np.zeros(v.shape), pixel_var=v, pixel_skew=g,
                      ref_tol=np.full(v.shape, 1e-6))


@pytest.mark.parametrize("correction", ["sidak", "bh", "bonferroni"])
def test_a_level_in_row_ranges_is_the_whole_level(correction):
    x = _level(5)
    assert row_bounds(x, 3) == [(0, 32), (32, 64), (64, 70)]
    whole, cov = levels.test_level(x, alpha=0.01, correction=correction, parts=1)
    for parts in (2, 3):
        split, cov2 = levels.test_level(x, alpha=0.01, correction=correction, parts=parts)
        assert (cov == cov2).all()
        for f in dataclasses.fields(whole):
            a, b = getattr(whole, f.name), getattr(split, f.name)
            assert (a.tobytes() == b.tobytes()) if isinstance(a, np.ndarray) else (repr(a) == repr(b)), f.name
    assert whole.n_tested > 0 and whole.untestable > 0  # both branches of the screen are exercised


def test_threads_and_splits_do_not_change_a_bit(monkeypatch):
    rng = np.random.default_rng(6)
    ref = np.full((90, 110), 2.0)
    ref[:20, :30] = 5.0
    x = ref + rng.exponential(0.3, (16, 90, 110)) - 0.3
    x[:, :20, :30] = 5.0  # constant pixels: the bound
    runs = []
    for n_threads, split in ((1, 10**9), (3, 1)):
        monkeypatch.setattr(threads, "THREADS", n_threads)
        monkeypatch.setattr(multiscale, "THREADS", n_threads)
        monkeypatch.setattr(multiscale, "SPLIT_ELEMENTS", split)
        runs.append(check(x, ref, workers=1))
    a, b = runs
    assert a.verdict == b.verdict and a.messages == b.messages
    for la, lb in zip(a.levels, b.levels):
        assert la.p_map.tobytes() == lb.p_map.tobytes() and la.p_adjusted.tobytes() == lb.p_adjusted.tobytes()
        assert la.t_map.tobytes() == lb.t_map.tobytes() and la.to_dict() == lb.to_dict()


def test_gather_once_then_run_at_any_alpha():
    rng = np.random.default_rng(7)
    ref = np.ones((40, 48))
    x = 1.02 * ref + rng.normal(0, 0.2, (20, 40, 48))
    inputs = gather_check(x, ref)
    loose = run_check(inputs, alpha=0.2)
    strict = run_check(inputs, alpha=0.001)
    again = run_check(inputs, alpha=0.2)
    direct = check(x, ref, alpha=0.2)
    assert loose.messages == again.messages == direct.messages  # inputs are not changed by a run
    assert loose.p_value == direct.p_value and loose.p_map.tobytes() == direct.p_map.tobytes()
    assert strict.alpha == 0.001 and loose.p_value == strict.p_value  # the global p does not depend on alpha
    assert loose.verdict == "biased" and strict.verdict in ("biased", "unbiased")


def test_the_outputs_are_the_same_files_with_or_without_the_forked_figure(tmp_path, monkeypatch):
    from ese_toolkit.plots import fork

    rng = np.random.default_rng(8)
    ref = np.ones((24, 40))
    res = check(1.1 * ref + rng.normal(0, 0.2, (12, 24, 40)), ref)
    forked = res.save(tmp_path / "a")
    monkeypatch.setattr(fork, "can_fork", lambda: False)
    here = res.save(tmp_path / "b")
    assert set(forked) == {"p_map", "p_adjusted", "t_map", "plot", "verdict"}
    for k in forked:
        assert forked[k].read_bytes() == here[k].read_bytes(), k


def test_window_max_is_scipys_maximum_filter():
    from scipy import ndimage

    from ese_toolkit.gates.screen import neighbourhood_tail, normal_skewness_max, window_max

    rng = np.random.default_rng(9)
    for _ in range(60):
        h, w = rng.integers(1, 30, 2)
        a = np.abs(rng.normal(size=(h, w, 1))) * (rng.random((h, w, 1)) < 0.3)
        r = int(rng.integers(0, 10))
        want = ndimage.maximum_filter(a, size=(2 * r + 1, 2 * r + 1, 1), mode="constant", cval=0.0)
        assert window_max(window_max(a, r, axis=0), r, axis=1).tobytes() == want.tobytes()
    v, g = _moments(10)
    t = neighbourhood_tail(v, g, n=24, k=1)
    want = ndimage.maximum_filter(np.where(v > 0, np.abs(g), 0.0), size=(17, 17, 1), mode="constant", cval=0.0)
    assert t.tobytes() == np.maximum(want - normal_skewness_max(24, 17 * 17), 0.0).tobytes() and (t > 0).any()
