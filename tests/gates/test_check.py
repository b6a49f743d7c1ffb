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
    r = check(renders, ref, alpha=0.05, image_test=False)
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
    r = check(a, reference_runs=b, image_test=False)
    from scipy import stats

    np.testing.assert_allclose(r.p_map[:, :, 0], stats.ttest_ind(a, b, axis=0, equal_var=False).pvalue, rtol=1e-9)
    assert r.test == "welch" and r.n_reference == 25
    # the same from a std image and its sample count
    r2 = check(a, b.mean(0), reference_std=b.std(0, ddof=1), reference_n=25, image_test=False)
    np.testing.assert_allclose(r2.p_map, r.p_map, rtol=1e-9)


# ------------------------------------------------------------------ calibration


@pytest.mark.parametrize("correction", ["sidak", "bh", "bonferroni"])
def test_check_calibrated_on_unbiased_sets(correction):
    rng = np.random.default_rng({"sidak": 11, "bh": 12, "bonferroni": 13}[correction])
    trials, alpha = 200, 0.05
    ref = np.ones((16, 16))
    fails = sum(not check(ref + rng.normal(0, 0.2, (20, 16, 16)), ref, alpha=alpha, correction=correction).passed for _ in range(trials))
    assert fails / trials <= _limit(alpha, trials)


def test_check_welch_calibrated_with_noisy_reference():
    rng = np.random.default_rng(21)
    trials, alpha = 200, 0.05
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


def test_zero_variance_pixels(rng):
    ref = np.ones((8, 8))
    ref[:2] = 0.0  # black background, exactly reproduced by every render
    x = ref + rng.normal(0, 0.1, (10, 8, 8))
    x[:, :2] = 0.0
    r = check(x, ref)
    assert r.passed and r.zero_variance == 16 and r.zero_variance_failing == 0
    assert np.all(r.p_map[:2] == 1.0)
    # Constant but unlike the reference: what an unbiased renderer shows where a
    # contribution is rarer than 1/N. A t-test cannot judge it: untestable (NaN),
    # left to the whole-image test, and named.
    x[:, 0, 0] = 0.25
    r = check(x, ref, tile=1)
    assert r.zero_variance_failing == 1 and np.isnan(r.p_map[0, 0, 0]) and r.n_tests == 63
    assert any("differ from the reference" in m for m in r.messages)
    # A whole constant region that is wrong is a bias the whole-image test sees.
    x[:, :2] = 0.5
    assert not check(x, ref, tile=1).passed


def test_rare_contributions_do_not_fail_an_unbiased_set(rng):
    # A pixel hit with probability 2% (value 50, mean 1.0) looks exactly like
    # "always 0" in most sets of 32 renders, or wildly skewed in the others.
    # The per-pixel t-test would fail the set; the screen and auto tiles don't.
    n, shape = 32, (32, 32)
    fails = {"screen": 0, "no screen": 0}
    for trial in range(10):
        r = np.random.default_rng(trial)
        x = r.normal(1.0, 0.1, (n, *shape))
        rare = r.random((n, 8, 8)) < 0.02
        x[:, :8, :8] = np.where(rare, 50.0, 0.0)
        ref = np.ones(shape)
        fails["screen"] += not check(x, ref, alpha=0.01).passed
        fails["no screen"] += not check(x, ref, alpha=0.01, tile=1, screen=False).passed
    assert fails["screen"] == 0
    assert fails["no screen"] >= 8


def test_auto_tile_picks_the_smallest_testable_size(rng):
    ref = np.ones((32, 32))
    x = ref + rng.normal(0, 0.1, (40, 32, 32))
    assert check(x, ref).tile == 1  # Gaussian pixels: per-pixel test
    # Exponential pixels at N=12 (skewness 2): too skewed per pixel, fine as 4x4 tiles.
    y = rng.exponential(1.0, (12, 32, 32))
    r = check(y, ref)
    assert r.tile > 1 and r.passed
    assert any("tile auto" in m for m in r.messages)


def test_broken_renders_are_skipped(rng):
    ref = np.ones((8, 8))
    x = list(ref + rng.normal(0, 0.1, (10, 8, 8)))
    x[3] = x[3].copy()
    x[3][2, 2] = np.nan
    x.append(np.ones((4, 4)))
    r = check(x, ref)
    assert r.n == 9 and len(r.skipped) == 2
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
    w, h, n, spp = 32, 24, 40, 64  # spp 64: enough samples per pixel that the caustic's fireflies are resolved
    ref = toy.reference(w, h)
    for alg in ("pt", "is"):
        r = check([toy.render(alg, width=w, height=h, spp=spp, seed=toy.run_seed(0, k)) for k in range(n)], ref)
        assert r.passed, (alg, r.messages)
    r = check([toy.render("pt-clamp", width=w, height=h, spp=spp, seed=toy.run_seed(0, k)) for k in range(n)], ref)
    assert not r.passed and r.image_bias < -0.02 and r.failing > 10


@pytest.mark.parametrize("folder", ["cbox_path", "cbox_ptracer", "cbox_path_spp8"])
def test_real_mitsuba_renders_pass_against_their_reference(folder):
    # 32 runs at 1-8 spp: most pixels are far too skewed for a per-pixel t-test
    # (a light seen by one jittered ray, or not). Auto tiles keep the gate quiet.
    from pathlib import Path

    d = Path(__file__).resolve().parents[2] / "fixtures" / folder
    r = check(d, alpha=0.01)
    assert r.passed, r.messages
    assert r.tile > 1
    assert not check(d, alpha=0.01, tile=1, screen=False).passed  # what a naive per-pixel test says
