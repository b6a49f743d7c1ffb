"""The bias gate `check`: calibration and power by seeded simulation, special pixels, the toy integrator and the fixtures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ese_toolkit.gates import CORRECTIONS, check, correct, pixel_moments, tile_means


def _limit(alpha: float, trials: int) -> float:
    return alpha + 2 * math.sqrt(alpha * (1 - alpha) / trials)


# ------------------------------------------------------------------ corrections


def test_corrections_against_closed_forms(rng):
    p = rng.random(50) * 0.1
    np.testing.assert_allclose(correct(p, "bonferroni"), np.minimum(50 * p, 1))
    np.testing.assert_allclose(correct(p, "sidak"), 1 - (1 - p) ** 50, rtol=1e-12)
    # BH step-up: q_(k) = min_{j >= k} m p_(j) / j
    order = np.sort(p)
    q = np.array([min(50 * order[j] / (j + 1) for j in range(k, 50)) for k in range(50)])
    np.testing.assert_allclose(np.sort(correct(p, "bh")), np.minimum(q, 1))
    assert set(CORRECTIONS) == {"sidak", "bh", "bonferroni"}
    with pytest.raises(ValueError, match="correction must be one of"):
        correct(p, "holm")


def test_tile_means_and_t_statistic_by_hand(rng):
    x = rng.random((5, 7, 1))
    t = tile_means(x, 3)
    assert t.shape == (2, 3, 1)
    assert t[1, 2, 0] == pytest.approx(x[3:, 6:, 0].mean())
    renders = rng.normal(1.0, 0.3, (12, 6, 6))
    ref = np.ones((6, 6))
    r = check(renders, ref, alpha=0.05, image_test=False, tile=1, screen=False)
    m, s = renders.mean(0), renders.std(0, ddof=1)
    from scipy import stats

    expected = stats.ttest_1samp(renders, ref, axis=0).pvalue
    np.testing.assert_allclose(r.p_map[:, :, 0], expected, rtol=1e-9)
    assert r.statistic == pytest.approx(np.abs((m - 1) / (s / np.sqrt(12))).max())
    pm = pixel_moments(renders, tile=2)
    np.testing.assert_allclose(pm.mean[:, :, 0], tile_means(m[:, :, None], 2)[:, :, 0])


def test_welch_matches_scipy(rng):
    a = rng.normal(1.0, 0.2, (15, 4, 4))
    b = rng.normal(1.0, 0.5, (25, 4, 4))
    r = check(a, reference_runs=b, image_test=False, tile=1, screen=False)
    from scipy import stats

    np.testing.assert_allclose(r.p_map[:, :, 0], stats.ttest_ind(a, b, axis=0, equal_var=False).pvalue, rtol=1e-9)
    assert r.test == "welch" and r.n_reference == 25
    # the same from a std image and its sample count
    r2 = check(a, b.mean(0), reference_std=b.std(0, ddof=1), reference_n=25, image_test=False, tile=1, screen=False)
    np.testing.assert_allclose(r2.p_map, r.p_map, rtol=1e-9)


# ------------------------------------------------------------------ calibration


@pytest.mark.parametrize("correction", ["sidak", "bh", "bonferroni"])
def test_check_calibrated_on_unbiased_sets(correction):
    rng = np.random.default_rng({"sidak": 11, "bh": 12, "bonferroni": 13}[correction])
    trials, alpha = 120, 0.05
    ref = np.ones((16, 16))
    fails = sum(not check(ref + rng.normal(0, 0.2, (20, 16, 16)), ref, alpha=alpha, correction=correction).passed for _ in range(trials))
    assert fails / trials <= _limit(alpha, trials)


def test_check_welch_calibrated_with_noisy_reference():
    rng = np.random.default_rng(21)
    trials, alpha = 120, 0.05
    ref = np.ones((16, 16))
    fails = 0
    for _ in range(trials):
        runs = ref + rng.normal(0, 0.3, (30, 16, 16))  # the reference is itself noisy
        fails += not check(ref + rng.normal(0, 0.2, (20, 16, 16)), reference_runs=runs, alpha=alpha).passed
    assert fails / trials <= _limit(alpha, trials)


def test_check_t_test_miscalibrated_by_a_noisy_reference_that_welch_accounts_for():
    # Treating a 30-run reference as exact inflates the false-alarm rate; Welch does not.
    rng = np.random.default_rng(22)
    ref = np.ones((16, 16))
    t_fail = w_fail = 0
    for _ in range(40):
        runs = ref + rng.normal(0, 0.6, (30, 16, 16))
        renders = ref + rng.normal(0, 0.2, (20, 16, 16))
        t_fail += not check(renders, runs.mean(0), alpha=0.05).passed
        w_fail += not check(renders, reference_runs=runs, alpha=0.05).passed
    assert t_fail > 3 * max(w_fail, 1)


# ------------------------------------------------------------------------ power


def test_check_catches_three_percent_bias():
    # reference 1.0, per-pixel Gaussian noise sigma 0.2, 48x64, N = 40, alpha 0.01
    rng = np.random.default_rng(41)
    ref = np.ones((48, 64))
    caught = sum(not check(1.03 * ref + rng.normal(0, 0.2, (40, 48, 64)), ref).passed for _ in range(20))
    assert caught >= 19


def test_check_catches_local_bias_per_pixel():
    # a 4x4 patch 30% too bright (sigma 0.2, N = 40): the whole-image mean barely moves, pixels fail
    rng = np.random.default_rng(42)
    ref = np.ones((48, 64))
    caught = 0
    for _ in range(10):
        x = ref + rng.normal(0, 0.2, (40, 48, 64))
        x[:, 10:14, 20:24] *= 1.3
        r = check(x, ref)
        caught += (not r.passed) and r.failing > 0
    assert caught == 10


# ------------------------------------------------------------ special pixels


def test_zero_variance_pixels_equal_to_the_reference_pass(rng):
    ref = np.ones((16, 16))
    ref[:4] = 0.0  # black background, exactly reproduced by every render
    x = ref + rng.normal(0, 0.1, (20, 16, 16))
    x[:, :4] = 0.0
    r = check(x, ref, tile=1)
    assert r.passed and r.zero_variance == 64
    assert np.all(r.p_map[:4] == 1.0) or np.all(np.isnan(r.p_map[:4]))  # equal: never tested as failing


def test_rare_contributions_do_not_fail_an_unbiased_set():
    # A pixel hit with probability 2% (value 50, mean 1.0) looks exactly like
    # "always 0" in most sets of 32 renders, or wildly skewed in the others.
    # The naive per-pixel t-test fails the set; the pooled screen does not.
    n, shape = 32, (32, 32)
    verdicts = []
    for trial in range(10):
        r = np.random.default_rng(trial)
        x = r.normal(1.0, 0.1, (n, *shape))
        rare = r.random((n, 8, 8)) < 0.02
        x[:, :8, :8] = np.where(rare, 50.0, 0.0)
        ref = np.ones(shape)
        verdicts.append(check(x, ref, alpha=0.01).verdict)
    assert "biased" not in verdicts
    # the rare hits also make the image mean skewed (pooled skewness ~0.75): honestly inconclusive, with a remedy
    r = check(x, ref, alpha=0.01)
    assert r.verdict == "inconclusive" and r.image_testable is False and r.renders_needed > n


def test_broken_renders_are_skipped(rng):
    ref = np.ones((8, 8))
    x = list(ref + rng.normal(0, 0.1, (10, 8, 8)))
    x[3] = x[3].copy()
    x[3][2, 2] = np.nan
    x.append(np.ones((4, 4)))
    r = check(x, ref)
    assert r.n == 9 and len(r.skipped) == 2 and r.verdict in ("unbiased", "inconclusive")
    assert "NaN" in r.skipped[0][1] and "wrong size" in r.skipped[1][1]


def test_bad_arguments(rng):
    ref = np.ones((8, 8))
    x = ref + rng.normal(0, 0.1, (10, 8, 8))
    with pytest.raises(ValueError, match="needs the reference's variance"):
        check(x, ref, test="welch")
    with pytest.raises(ValueError, match="reference_n"):
        check(x, ref, reference_std=np.ones((8, 8)))
    with pytest.raises(ValueError, match="alpha"):
        check(x, ref, alpha=1.5)
    with pytest.raises(ValueError, match="wrong size: 8x8, expected 4x4"):
        check(x, np.ones((4, 4)))
    with pytest.raises(ValueError, match="no reference"):
        check(x)
    with pytest.raises(ValueError, match="at least 2 usable"):
        check([ref], ref)


def test_save_on_failure_only_and_never_overwrites(rng, tmp_path):
    ref = np.ones((8, 8))
    check(ref + rng.normal(0, 0.1, (10, 8, 8)), ref, save_dir=tmp_path / "s")
    assert not (tmp_path / "s").exists()
    for _ in range(2):
        check(1.2 * ref + rng.normal(0, 0.1, (10, 8, 8)), ref, save_dir=tmp_path / "s")
    names = sorted(p.name for p in (tmp_path / "s").iterdir())
    assert len([n for n in names if n.endswith("p_map.exr")]) == 2
    assert len([n for n in names if n.endswith("p_hist.png")]) == 2


# --------------------------------------------------------------------- compare()


# ----------------------------------------------------------------- toy integrator


def test_toy_integrator_against_its_exact_reference():
    toy = pytest.importorskip("ese_toolkit.render.toy")
    w, h, n, spp = 32, 24, 32, 16
    ref = toy.reference(w, h)
    for alg in ("pt", "is"):
        r = check([toy.render(alg, width=w, height=h, spp=spp, seed=toy.run_seed(0, k)) for k in range(n)], ref)
        assert r.verdict != "biased", (alg, r.messages)
    r = check([toy.render("pt-clamp", width=w, height=h, spp=spp, seed=toy.run_seed(0, k)) for k in range(n)], ref)
    assert r.verdict == "biased" and r.image_bias < -0.02, r.messages


@pytest.mark.parametrize("folder", ["cbox_path", "cbox_ptracer", "cbox_path_spp8"])
def test_real_mitsuba_renders_pass_against_their_reference(folder):
    # 32 runs at 1-8 spp: most pixels are far too skewed for a per-pixel t-test
    # (a light seen by one jittered ray, or not). The screened tile levels keep the gate quiet.
    from pathlib import Path

    d = Path(__file__).resolve().parents[2] / "fixtures" / folder
    r = check(d, alpha=0.01)
    assert r.verdict == "unbiased", r.messages
    assert r.tile > 1 and r.levels[0].n_tested < r.levels[0].n_elements  # per pixel: mostly too skewed
    assert check(d, alpha=0.01, tile=1, screen=False).verdict == "biased"  # what a naive per-pixel test says


# ------------------------------------------- calibration on Monte Carlo-like noise


def _pixels(kind, rng, size):
    if kind == "exponential":
        return rng.exponential(1.0, size), 1.0
    if kind == "zero_inflated":
        return rng.binomial(2, 0.1, size) / 0.2, 1.0
    u = rng.random((4, *size))  # fireflies: 4 spp of 1/(u + 0.05), mean log(21)
    return (1.0 / (u + 0.05)).mean(axis=0), math.log(21.0)


@pytest.mark.parametrize("kind", ["exponential", "zero_inflated", "fireflies"])
def test_check_calibrated_on_skewed_pixels_where_the_naive_test_is_not(kind):
    # 80 unbiased sets of 16 renders, 16x16, exact reference, alpha 0.05.
    rng = np.random.default_rng({"exponential": 51, "zero_inflated": 52, "fireflies": 53}[kind])
    trials, alpha = 80, 0.05
    verdicts, naive = [], 0
    for _ in range(trials):
        x, mean = _pixels(kind, rng, (16, 16, 16))
        ref = np.full((16, 16), mean)
        verdicts.append(check(x, ref, alpha=alpha).verdict)
        naive += check(x, ref, alpha=alpha, tile=1, screen=False).verdict == "biased"
    assert verdicts.count("biased") / trials <= _limit(alpha, trials)
    assert verdicts.count("inconclusive") / trials <= 0.2  # a verdict, not a shrug
    if kind != "zero_inflated":  # (zero-inflated pixels mostly fail the naive test at N = 32, not at 16x16, N = 16)
        assert naive / trials >= 3 * alpha  # the per-pixel t at Šidák levels: far above alpha


@pytest.mark.parametrize("kind", ["exponential", "zero_inflated", "fireflies"])
def test_check_power_on_skewed_pixels(kind):
    # the same noise at 32x32, 10% too bright everywhere (N = 16), or 10% too dark
    rng = np.random.default_rng(61)
    caught = 0
    for i in range(20):
        x, mean = _pixels(kind, rng, (16, 32, 32))
        caught += check(x * (1.1 if i % 2 else 0.9), np.full((32, 32), mean)).verdict == "biased"
    assert caught >= 19


# ------------------------------------------------------------ constant regions


def test_constant_region_above_the_reference_is_biased():
    # Markov: an unbiased non-negative pixel with mean r shows c > r in all N renders with chance <= (r/c)^N
    rng = np.random.default_rng(71)
    x = rng.poisson(2.0, (32, 32, 32)) / 2.0
    ref = np.ones((32, 32))
    x[:, 10:13, 10:13] = 6.0
    ref[10:13, 10:13] = 5.0
    r = check(x, ref)
    assert r.verdict == "biased" and r.zero_variance_failing > 0
    assert any(lv.n_constant and lv.failing for lv in r.levels)


@pytest.mark.parametrize("max_value", [None, 8.0])
def test_constant_region_below_the_reference_is_biased(max_value):
    # issue 10, defect 1: a 3x3 emitter shown at 4.0 where the reference has 5.0, on Poisson noise, N = 32
    caught = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        x = rng.poisson(2.0, (32, 64, 64)) / 2.0
        ref = np.ones((64, 64))
        i, j = rng.integers(0, 61, 2)
        x[:, i : i + 3, j : j + 3] = 4.0
        ref[i : i + 3, j : j + 3] = 5.0
        caught += check(x, ref, max_value=max_value).verdict == "biased"
    assert caught >= 19


def test_constant_bound_by_hand():
    from ese_toolkit.gates.constant import constant_log_bound

    lb = constant_log_bound(np.array([6.0, 4.0, 0.98, 1.0]), np.array([5.0, 5.0, 1.0, 0.98]), 32, 10.0)
    np.testing.assert_allclose(np.exp(lb), [(5 / 6) ** 32, (5 / 6) ** 32, (9.0 / 9.02) ** 32, 0.98**32])


def test_emitter_edge_pixels_that_never_miss_keep_passing():
    # pixels 98% covered by an emitter (value 10): at 1 spp, no miss in 32 runs has chance 0.98^32 = 0.52
    rng = np.random.default_rng(72)
    ref = np.ones((32, 32))
    ref[4:6, 8:24] = 0.98 * 10 + 0.02 * 1.0
    fails = 0
    for _ in range(10):
        x = rng.poisson(2.0, (32, 32, 32)) / 2.0
        hit = rng.random((32, 2, 16)) < 0.98
        x[:, 4:6, 8:24] = np.where(hit, 10.0, x[:, 4:6, 8:24])
        fails += check(x, ref).verdict == "biased"
    assert fails == 0


# ------------------------------------------------------------ verdicts and inputs


def test_three_verdicts_and_the_inconclusive_hook(rng):
    ref = np.ones((32, 32))
    x = rng.lognormal(0.0, 1.5, (4, 32, 32)) / math.exp(1.125)  # 4 renders, skewness ~30 per pixel: nothing is testable
    r = check(x, ref)
    assert r.verdict == "inconclusive" and not r.passed and r.inconclusive_reasons
    assert r.renders_needed is not None and r.renders_needed > 4
    assert "renders" in r.inconclusive_reasons[0]
    g = ref + rng.normal(0, 0.2, (20, 32, 32))
    assert check(g, ref).verdict == "unbiased"
    r = check(g, ref, inconclusive_reasons=["renders are not independent (same seed?)"])
    assert r.verdict == "inconclusive" and r.inconclusive_reasons == ("renders are not independent (same seed?)",)
    assert check(1.2 * g, ref, inconclusive_reasons=["x"]).verdict == "biased"  # a rejection still counts
    d = r.to_dict()
    assert d["verdict"] == "inconclusive" and d["inconclusive_reasons"] and len(d["levels"]) == 5


def test_raw_failing_share_counts_tested_elements_only(rng):
    ref = np.ones((16, 16))
    x = ref + rng.normal(0, 0.2, (20, 16, 16))
    x[:, :8] = 1.0  # half the image constant and equal: never in the denominator
    r = check(x, ref, tile=1, screen=False, alpha=0.5)
    tested = np.isfinite(r.p_map)
    assert tested.sum() == 128 and r.raw_failing_share == pytest.approx(float((r.p_map[tested] < 0.5).mean()))


def test_check_on_an_analysis(tmp_path):
    from ese_toolkit.analysis import analyze
    from ese_toolkit.io import write_exr

    rng = np.random.default_rng(81)
    (tmp_path / "set" / "renders").mkdir(parents=True)
    ref = np.ones((16, 16, 3))
    write_exr(tmp_path / "set" / "reference.exr", ref)
    for i in range(20):
        write_exr(tmp_path / "set" / "renders" / f"r_{i:02d}.exr", ref + rng.normal(0, 0.2, ref.shape))
    an = analyze(tmp_path / "set", workers=1, examples=False)
    direct = check(tmp_path / "set")
    via = check(an)
    assert via.verdict == direct.verdict == "unbiased" and via.p_value == pytest.approx(direct.p_value)
    # an analysis of arrays has no renders to re-read: honest, not the unscreened per-pixel test
    bare = check(analyze(rng.exponential(1.0, (20, 16, 16)), np.ones((16, 16)), workers=1, examples=False))
    assert bare.verdict == "inconclusive" and "renders" in bare.inconclusive_reasons[0]


def test_welch_with_reference_runs_calibrated_on_skewed_pixels():
    # exponential renders (N = 16) against 32 exponential reference runs: the runs' mean is screened too
    rng = np.random.default_rng(91)
    trials, alpha = 60, 0.05
    verdicts = [check(rng.exponential(1.0, (16, 16, 16)), reference_runs=rng.exponential(1.0, (32, 16, 16)), alpha=alpha).verdict for _ in range(trials)]
    assert verdicts.count("biased") / trials <= _limit(alpha, trials)
    assert verdicts.count("unbiased") / trials >= 0.8
    x, runs = rng.exponential(1.0, (16, 32, 32)), rng.exponential(1.0, (32, 32, 32))
    r = check(0.9 * x, reference_runs=runs)
    assert r.test == "welch" and r.verdict == "biased"


def test_pooled_skewness_sees_the_tail_a_pixel_missed():
    # 32 renders of 16x16 pixels with a rare bright path (2%, value 20, else 0.5): most pixels' own
    # samples miss it (sample skewness NaN or small); the pooled skewness of every pixel is the neighbourhood's
    from ese_toolkit.gates.screen import pooled_skewness

    rng = np.random.default_rng(93)
    x = np.where(rng.random((32, 16, 16, 1)) < 0.02, 20.0, 0.5) + rng.normal(0, 0.05, (32, 16, 16, 1))
    pm = pixel_moments(x[..., 0], skewness=True)
    own = np.abs(np.nan_to_num(pm.skewness))
    g = pooled_skewness(pm.variance, pm.skewness, n=32, pixel_variance=pm.variance, pixel_skewness=pm.skewness)
    missed = own < 1.0  # pixels whose 32 samples did not hold the tail
    assert missed.sum() > 50
    assert np.all(np.abs(g[missed]) > 2.0)  # the pooled estimate still sees it: they are not t-tested


def test_constant_tile_bound_multiplies_over_its_pixels():
    from ese_toolkit.gates.constant import tile_constant_log_bound

    varying = np.zeros((4, 4, 1), bool)
    varying[0, 0] = True
    lb = np.full((4, 4, 1), np.log(0.5))
    const, lsum = tile_constant_log_bound(varying, lb, 2)
    assert const[:, :, 0].tolist() == [[False, True], [True, True]]
    np.testing.assert_allclose(np.exp(lsum[1, 1, 0]), 0.5**4)


# ------------------------------------------------------- reference precision (issue 21)


def _deterministic_half(rng, bias=0.0, ref_offset=1e-6):
    """32x32: the left half deterministic (renders agree to 1e-9), the right half N(1, 0.2); a float32 reference
    whose deterministic pixels are ``ref_offset`` (relative) off, as a float32 film summed over many spp leaves them."""
    v = 0.4154547
    x = rng.normal(1.0, 0.2, (32, 32, 32))
    x[:, :, :16] = v + rng.normal(0, 1e-9, (32, 32, 16))
    ref = np.ones((32, 32))
    ref[:, :16] = v * (1 + ref_offset)
    return x * (1 + bias), ref.astype(np.float32)


def test_a_difference_within_the_references_float32_precision_is_not_a_bias():
    rng = np.random.default_rng(101)
    x, ref = _deterministic_half(rng)
    r = check(x, ref)
    assert r.verdict == "unbiased", r.messages
    assert r.reference_precision == pytest.approx((16384 + 1) * 2.0**-24)  # float32 of unknown spp
    assert any(m.startswith("reference precision:") and "float32" in m for m in r.messages)
    # the same data with the reference taken as exact: the last bits make a verdict (t ~ 1e-6 * 0.4 / 2e-10 = 2000)
    exact = check(x, ref, reference_precision=0.0)
    assert exact.verdict == "biased" and "pixels" in exact.rejected_by
    # a real 1% bias, on the deterministic pixels and the noisy ones, is still biased
    assert check(*_deterministic_half(rng, bias=0.01)).verdict == "biased"
    xb, refb = _deterministic_half(rng)
    xb[:, :, 16:] *= 1.01
    assert check(xb, refb).verdict == "biased"


def test_the_tolerance_follows_the_references_spp_from_its_sidecar(tmp_path):
    from ese_toolkit.io import write_exr
    from ese_toolkit.io.metadata import write_sidecar

    rng = np.random.default_rng(102)
    x, ref = _deterministic_half(rng, ref_offset=1e-4)  # beyond (256 + 1) u = 1.5e-5, within (16384 + 1) u = 9.8e-4
    write_exr(tmp_path / "ref.exr", ref)
    assert check(x, tmp_path / "ref.exr").verdict == "unbiased"  # spp unknown: S = 16384 assumed
    write_sidecar(tmp_path / "ref.exr", spp=256)
    r = check(x, tmp_path / "ref.exr")
    assert r.verdict == "biased" and r.reference_spp == 256 and r.reference_precision == pytest.approx(257 * 2.0**-24)
    assert check(x, tmp_path / "ref.exr", reference_spp=32000).verdict == "unbiased"
    assert check(x, tmp_path / "ref.exr", reference_precision=2e-4).reference_precision == 2e-4
    assert check(x, ref.astype(np.float64)).reference_precision == 0.0  # a float64 array is exact
    with pytest.raises(ValueError, match="reference_precision"):
        check(x, ref, reference_precision=-1.0)
    with pytest.raises(ValueError, match="reference_spp"):
        check(x, ref, reference_spp=0)


def test_reference_precision_keeps_the_calibration_and_shrinks_t_by_the_tolerance(rng):
    # noisy pixels: shrinking d by 1e-3 x |ref| moves t by 1e-3 / se (se = 0.2 / sqrt(20)): the p-map equals scipy's
    # t-test on the shrunk difference
    from scipy import stats

    ref = np.ones((8, 8))
    x = ref + 0.05 + rng.normal(0, 0.2, (20, 8, 8))
    r = check(x, ref, tile=1, screen=False, image_test=False, reference_precision=1e-3)
    m, s = x.mean(0), x.std(0, ddof=1) / np.sqrt(20)
    d = np.sign(m - 1) * np.maximum(np.abs(m - 1) - 1e-3, 0)
    np.testing.assert_allclose(r.p_map[:, :, 0], 2 * stats.t.sf(np.abs(d / s), 19), rtol=1e-9)


# ------------------------------------------------------------- one story per verdict


def test_biased_never_comes_with_zero_elements_fail_and_the_map_locates_a_darkened_region():
    # issue 21: a 16x16 region 30% darker on skewed (lognormal) noise: no tile level rejects, the whole image does
    rng = np.random.default_rng(111)
    hits = image_only = 0
    for trial in range(5):
        x = rng.lognormal(0, 1.2, (32, 64, 64)) / np.exp(0.72)
        i, j = rng.integers(0, 48, 2)
        x[:, i : i + 16, j : j + 16] *= 0.7
        r = check(x, np.ones((64, 64)))
        assert r.verdict == "biased" and r.rejected_by, r.messages
        head = r.messages[0]
        assert "0 elements fail" not in head and not any(m.startswith("inconclusive") for m in r.messages)
        if r.rejected_by == ("whole image",):
            image_only += 1
            assert head.startswith("biased: the whole-image mean is off") and f"map at {r.tile}x{r.tile} tiles" in head
            assert r.tile == max(lv.tile for lv in r.levels if lv.n_tested)  # the coarsest t-tested level
        else:
            assert head.startswith(f"biased: rejected by the {r.rejected_by[0]}")
        assert "max |t| = 0," not in r.summary_line() and "global p = 0 " not in r.summary_line()
        k = r.tile
        a, b = np.unravel_index(np.nanargmax(-r.t_map[:, :, 0]), r.t_map.shape[:2])  # most negative t: too dark
        hits += (a * k < i + 16 and (a + 1) * k > i) and (b * k < j + 16 and (b + 1) * k > j)
    assert hits == 5 and image_only >= 1  # located by the t map of the level that rejected, or of the coarsest t-tested one


def test_every_verdict_states_its_coverage_and_the_same_rule(rng):
    ref = np.ones((16, 16))
    x = ref + rng.normal(0, 0.2, (20, 16, 16))
    x[:, :4] = 1.0  # constant and equal: covered
    x[:, 4:8] = 1.0 + 1e-3  # constant, unlike the reference, too close for the bound: untested
    r = check(x, ref, tile=1, screen=False)
    assert r.levels[0].coverage == pytest.approx(0.75) and r.coverage["1"] == pytest.approx(0.75)
    assert r.coverage["any"] == pytest.approx(0.75) and "more than 50%" in r.coverage["rule"]
    lines = [m for m in r.messages if m.startswith("coverage")]
    assert len(lines) == 1 and "pixels 75.0%" in lines[0]
    g = check(ref + rng.normal(0, 0.2, (20, 16, 16)), ref)
    skew = check(rng.lognormal(0.0, 1.5, (4, 16, 16)) / math.exp(1.125), ref)
    rules = {m.split("rule: ", 1)[1] for res in (r, g, skew) for m in res.messages if m.startswith("coverage")}
    assert len(rules) == 1 and g.verdict == "unbiased" and skew.verdict == "inconclusive"
    d = g.to_dict()
    assert set(d["coverage"]) == {"1", "2", "4", "8", "any", "rule"} and d["rejected_by"] == []
    assert d["toolkit_version"] and d["inputs"]["reference"] == "arrays" and len(d["reference_digest"]) == 32


# ------------------------------------------------------- self-convergence vs the reference's noise


def _spp_folder(root, *, bias=1.0, n=16, seed=121, ref_spp=4096):
    """Renders at 256 spp and a reference at ``ref_spp`` of the same per-sample noise (sigma 1), with sidecars."""
    from ese_toolkit.io import write_exr
    from ese_toolkit.io.metadata import write_sidecar

    rng = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    truth = np.full((64, 64, 1), 2.0)
    write_exr(root / "reference.exr", truth + rng.normal(0, 1 / np.sqrt(ref_spp), truth.shape))
    write_sidecar(root / "reference.exr", spp=ref_spp)
    for k in range(n):
        p = root / "renders" / f"r_{k:03d}.exr"
        write_exr(p, bias * truth + rng.normal(0, 1 / 16, truth.shape))
        write_sidecar(p, spp=256)
    return root


def test_a_floor_the_references_noise_explains_is_not_bias(tmp_path):
    d = _spp_folder(tmp_path / "a")
    r = check(d)
    sc = [m for m in r.messages if m.startswith("self-convergence")]
    assert len(sc) == 1 and "as converged as the reference" in sc[0] and "256/4096" in sc[0], sc
    assert r.reference_spp == 4096
    assert any("Welch" in m and "reference's own noise" in m for m in r.messages)  # 16 x 256 / 4096 = 1x the mean's variance
    # the reference's spp unknown (no sidecar, not given): the same floor is reported as levelling off, unexplained
    (d / "reference.json").unlink()
    sc = [m for m in check(d).messages if m.startswith("self-convergence")][0]
    assert "levels off at b^2" in sc and "as converged" not in sc
    # given on the command line instead of the sidecar
    assert "as converged as the reference" in [m for m in check(d, reference_spp=4096).messages if m.startswith("self-convergence")][0]
    # a real 3% bias levels off far above the reference's noise
    sc = [m for m in check(_spp_folder(tmp_path / "b", bias=1.03)).messages if m.startswith("self-convergence")][0]
    assert "accounts for only" in sc and "as converged" not in sc


def test_reference_precision_applies_to_reference_runs_in_welchs_test():
    # deterministic pixels: the renders agree to 1e-9, 16 float32 reference runs all show the value 1e-6 too high
    rng = np.random.default_rng(103)
    x, ref = _deterministic_half(rng)
    runs = np.repeat(ref[None], 16, axis=0) + np.where(np.arange(32) < 16, 0.0, 1.0)[None, None, :] * rng.normal(0, 0.2, (16, 32, 32))
    runs = runs.astype(np.float32)
    r = check(x, reference_runs=runs)
    assert r.test == "welch" and r.verdict == "unbiased", r.messages
    assert r.reference_precision == pytest.approx((16384 + 1) * 2.0**-24)
    assert check(x, reference_runs=runs, reference_precision=0.0).verdict == "biased"
