"""The regression gate `compare` and its ratio test: calibration and power by seeded simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ese_toolkit import __version__
from ese_toolkit.analysis import analyze
from ese_toolkit.gates import compare, mse_ratio_test


def _limit(alpha: float, trials: int) -> float:
    return alpha + 2 * math.sqrt(alpha * (1 - alpha) / trials)


def test_compare_calibrated_on_equal_sets():
    rng = np.random.default_rng(31)
    trials, alpha = 300, 0.05
    fails = 0
    for i in range(trials):
        # per-render MSE of 16x16 error images, N = 20 each, plus rare fireflies (heavy tails)
        def mse():
            e2 = rng.normal(0, 0.2, (20, 256)) ** 2 + (rng.random((20, 256)) < 0.003) * rng.pareto(1.5, (20, 256)) * 5
            return e2.mean(axis=1)

        fails += mse_ratio_test(mse(), mse(), seed=i, n_boot=1000).p_worse < alpha
    assert fails / trials <= _limit(alpha, trials)


def test_compare_equal_time_calibrated():
    rng = np.random.default_rng(32)
    trials, alpha = 200, 0.05
    fails = 0
    for i in range(trials):
        m = lambda: rng.gamma(5, 0.2, 20)  # noqa: E731
        t = lambda: rng.normal(2.0, 0.2, 20)  # noqa: E731
        fails += mse_ratio_test(m(), m(), baseline_time=t(), candidate_time=t(), seed=i, n_boot=1000).p_worse < alpha
    assert fails / trials <= _limit(alpha, trials)


def test_compare_catches_twice_the_variance():
    rng = np.random.default_rng(43)
    caught = 0
    for i in range(20):
        base = (rng.normal(0, 0.2, (60, 256)) ** 2).mean(axis=1)
        cand = (rng.normal(0, 0.2 * math.sqrt(2), (60, 256)) ** 2).mean(axis=1)
        r = mse_ratio_test(base, cand, seed=i, n_boot=1000)
        caught += r.p_worse < 0.01 and r.low > 1
    assert caught == 20


def test_compare_end_to_end_bands_and_bias(rng, tmp_path):
    ref = np.ones((16, 16))
    base = analyze(ref + rng.normal(0, 0.1, (40, 16, 16)), ref, workers=1, examples=False)
    # candidate: the same white noise plus low-frequency (smooth) noise: worse at low frequencies only
    yy, xx = np.mgrid[0:16, 0:16] / 16
    smooth = np.array([rng.normal(0, 0.1) * np.cos(2 * np.pi * xx) + rng.normal(0, 0.1) * np.sin(2 * np.pi * yy) for _ in range(40)])
    cand_px = ref + rng.normal(0, 0.1, (40, 16, 16)) + smooth
    r = compare(base, analyze(cand_px, ref, workers=1, examples=False), n_boot=1000)
    assert r.verdict == "regression" and r.failed and r.low > 1
    mean = r.bands[r.bands.band == "mean"].set_index("range")
    assert mean.loc["low", "worse"] and not mean.loc["high", "worse"]
    assert "mean/low" in r.worse_bands() and "mean/high" not in r.worse_bands()
    assert r.bias is None and any("not checked for bias" in m for m in r.messages)
    # the reverse is an improvement
    r2 = compare(analyze(cand_px, ref, workers=1, examples=False), base, n_boot=1000)
    assert r2.verdict == "improvement" and not r2.failed


def _timed_folder(root, name, sigma, t, spp, rng, n=24):
    from ese_toolkit.io import write_exr, write_sidecar

    d = root / name
    (d / "renders").mkdir(parents=True)
    write_exr(d / "reference.exr", np.full((12, 12, 3), 0.5))
    for i in range(n):
        p = d / "renders" / f"r_{i:03d}.exr"
        write_exr(p, 0.5 + rng.normal(0, sigma, (12, 12, 3)))
        write_sidecar(p, time_s=t, spp=spp)
    return d


def test_compare_equal_time_from_saved_analyses(tmp_path):
    rng = np.random.default_rng(5)
    base = _timed_folder(tmp_path, "base", 0.1, 1.0, 16, rng)
    cand = _timed_folder(tmp_path, "cand", 0.1 * math.sqrt(2), 0.25, 4, rng)  # twice the MSE in a quarter of the time, at other spp
    r = compare(base, cand, workers=1, n_boot=1000)
    assert r.equal_time and r.metric == "E[MSE] x mean time" and r.verdict == "improvement"
    assert "automatic" in r.mode_reason and "spp differ (16 vs 4 spp)" in r.mode_reason
    assert r.ratio == pytest.approx(0.5, rel=0.15)
    assert r.timing is not None and r.timing.ratio == pytest.approx(0.25) and r.to_dict()["timing"]["label"] == "timing measured in two runs"
    assert any("come from two runs" in w for w in r.warnings)
    assert r.bias is not None and r.bias.passed
    r = compare(base, cand, equal_time=False, workers=1, n_boot=1000)
    assert r.verdict == "regression" and r.ratio == pytest.approx(2.0, rel=0.15) and "different sample budgets" in r.mode_reason
    # a saved analysis (time-normalised on disk) gives the same ratio as its render folder
    an = analyze(base, workers=1)
    an.save(tmp_path / "base-analysis", plots=False, report=False)
    r2 = compare(tmp_path / "base-analysis", cand, equal_time=False, workers=1, n_boot=1000)
    assert r2.ratio == pytest.approx(r.ratio, rel=1e-5)
    r3 = compare(tmp_path / "base-analysis", cand, workers=1, n_boot=1000)
    assert r3.equal_time and r3.ratio == pytest.approx(compare(base, cand, workers=1, n_boot=1000).ratio, rel=1e-5)


def test_same_spp_with_times_is_equal_samples_and_reports_the_time_ratio(tmp_path):
    """Same spp and times on both sides: the verdict is on E[MSE]; the time ratio is its own figure, with a warning."""
    rng = np.random.default_rng(6)
    base = _timed_folder(tmp_path, "base", 0.1, 1.0, 4, rng)
    cand = _timed_folder(tmp_path, "cand", 0.1, 0.5, 4, rng)  # same noise, twice as fast: equal samples says pass
    r = compare(base, cand, workers=1, n_boot=1000)
    assert not r.equal_time and r.verdict == "pass" and r.metric == "E[MSE]"
    assert r.mode_reason.startswith("equal-sample comparison (automatic): both sides at 4 spp")
    assert r.timing.ratio == pytest.approx(0.5) and r.timing.low == r.timing.high == pytest.approx(0.5)
    assert any("mean render time differs" in w for w in r.warnings)
    assert any(m.startswith("time ratio candidate/baseline = 0.5") and "timing measured in two runs" in m for m in r.messages)
    d = r.to_dict()
    assert d["mode"] == "equal samples" and d["timing"]["ratio"] == pytest.approx(0.5) and d["warnings"] == list(r.warnings)
    assert d["inputs"]["baseline"]["path"] == str(base.resolve()) and d["inputs"]["candidate"]["kind"] == "renders"
    assert d["reference"]["path"] == str(cand / "reference.exr") and d["toolkit_version"] == __version__
    forced = compare(base, cand, equal_time=True, workers=1, n_boot=1000)
    assert forced.equal_time and forced.verdict == "improvement" and "rests on the timing of two runs" in forced.mode_reason


def test_bias_check_rides_on_the_analysis_and_the_candidate_is_decoded_once(tmp_path, monkeypatch):
    """compare's bias check of the candidate rides on the candidate's analysis (:mod:`ese_toolkit.gates.candidate`):
    every render file is decoded once, and 1 and 2 workers give the same numbers."""
    from collections import Counter
    from pathlib import Path

    from ese_toolkit import parallel
    from ese_toolkit.io import readers, write_exr

    rng = np.random.default_rng(31)
    ref = np.full((12, 16, 3), 0.5)
    write_exr(tmp_path / "ref.exr", ref)
    for side, spread, bias in (("base", 0.2, 0.0), ("cand", 0.3, 0.04)):
        (tmp_path / side).mkdir()
        for i in range(24):
            write_exr(tmp_path / side / f"r_{i:03d}.exr", ref + bias + rng.gamma(0.5, spread, ref.shape) - 0.5 * spread)
    opened: Counter = Counter()
    inner = readers.READ_IMAGE_METHODS["OpenEXR"]

    def counting(path, **kw):
        opened[(Path(path).parent.name, Path(path).name)] += 1
        return inner(path, **kw)

    monkeypatch.setitem(readers.READ_IMAGE_METHODS, "OpenEXR", counting)
    late = compare(tmp_path / "base", tmp_path / "cand", reference=tmp_path / "ref.exr", workers=1, n_boot=500)
    # the bias check and the analysis: one decode of every render (the first is also probed by each side's
    # layout resolution, ese_toolkit.analysis.layout, a read of one file per command)
    for side in ("cand", "base"):
        assert [opened[(side, f"r_{i:03d}.exr")] for i in range(1, 24)] == [1] * 23, side
    assert opened[("cand", "r_000.exr")] <= 3
    monkeypatch.setitem(readers.READ_IMAGE_METHODS, "OpenEXR", inner)
    try:
        early = compare(tmp_path / "base", tmp_path / "cand", reference=tmp_path / "ref.exr", workers=2, n_boot=500)
    finally:
        parallel.shutdown()
    np.testing.assert_array_equal(early.candidate_mse, late.candidate_mse)
    assert early.bias.verdict == late.bias.verdict == "biased"
    assert early.bias.p_value == late.bias.p_value and early.bias.failing == late.bias.failing
    assert early.bias.messages == late.bias.messages
    assert early.messages == late.messages
