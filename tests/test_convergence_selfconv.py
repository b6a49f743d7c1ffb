"""Self-convergence: ``E[MSE_k] = b^2 + v/k`` from one folder, streaming and mergeable."""

from __future__ import annotations

import numpy as np
import pytest

from ese_toolkit.color import to_scalar
from ese_toolkit.rates import SelfConvergenceAccumulator, bias_message, self_convergence
from ese_toolkit.errors import InputError
from ese_toolkit.render.toy import reference, render


def _skewed(rng: np.random.Generator, shape, *, bias: float = 0.0) -> np.ndarray:
    """Zero-inflated, skewed render noise with mean ``bias`` per pixel (fireflies included)."""
    x = rng.exponential(1.0, shape) * (rng.random(shape) < 0.3) + (rng.random(shape) < 0.01) * rng.pareto(5.0, shape) * 30
    return x - (0.3 + 0.01 * 30 / 4.0) + bias


def _fit(images, ref):
    acc = SelfConvergenceAccumulator(ref)
    for x in images:
        acc.add(x)
    return acc.result()


def test_group_mse_matches_direct_computation(rng):
    ref = rng.normal(0, 1, (6, 5))
    imgs = [ref + rng.normal(0, 1, (6, 5)) for _ in range(37)]
    acc = SelfConvergenceAccumulator(ref)
    for x in imgs:
        acc.add(x)
    assert acc.n == 37
    for j, k in enumerate((1, 2, 4, 8, 16, 32)):
        direct = [np.mean((np.mean(imgs[g * k:(g + 1) * k], axis=0) - ref) ** 2) for g in range(37 // k)]
        np.testing.assert_allclose(acc.group_mse[j], direct, rtol=1e-12)


@pytest.mark.parametrize("sizes", [[16, 16, 32], [8, 8, 8, 8, 32], [37, 27]])
def test_merge(rng, sizes):
    ref = np.zeros((4, 4))
    imgs = [rng.normal(0, 1, (4, 4)) for _ in range(sum(sizes))]
    whole = SelfConvergenceAccumulator(ref)
    for x in imgs:
        whole.add(x)
    parts, i = [], 0
    for n in sizes:
        p = SelfConvergenceAccumulator(ref)
        for x in imgs[i:i + n]:
            p.add(x)
        parts.append(p)
        i += n
    merged = parts[0]
    for p in parts[1:]:
        merged.merge(p)
    assert merged.n == whole.n
    assert [len(m) for m in merged.group_mse] == [len(m) for m in whole.group_mse]
    np.testing.assert_allclose(sorted(merged.group_mse[0]), sorted(whole.group_mse[0]), rtol=1e-12)
    if all(n % 16 == 0 for n in sizes):  # chunks of whole top-level groups: the same groups as one pass
        for a, b in zip(merged.group_mse, whole.group_mse):
            np.testing.assert_allclose(sorted(a), sorted(b), rtol=1e-12)
        assert merged.result().bias2.value == pytest.approx(whole.result().bias2.value, rel=1e-9)


def test_fit_recovers_floor_and_slope():
    # analytic truth: renders = bias + N(0, sigma^2) per pixel give b^2 = bias^2, v = sigma^2
    rng = np.random.default_rng(1)
    sc = _fit([0.5 + rng.normal(0, 2.0, (64, 64)) for _ in range(64)], np.zeros((64, 64)))
    assert sc.bias2.value == pytest.approx(0.25, abs=0.02)
    assert sc.v == pytest.approx(4.0, rel=0.03)
    assert sc.bias2.low > 0 and sc.levels_off and sc.verdict == "levels off at b^2"


def test_calibration_and_power_on_skewed_noise():
    """b^2 interval covers 0 for unbiased renders (false alarms over seeded trials), excludes it for a small bias."""
    rng = np.random.default_rng(2)
    cover = [(lambda b: b.low <= 0 <= b.high)(_fit([_skewed(rng, (12, 12)) for _ in range(32)], np.zeros((12, 12))).bias2) for _ in range(40)]
    power = [_fit([_skewed(rng, (12, 12), bias=0.25) for _ in range(32)], np.zeros((12, 12))).levels_off for _ in range(20)]
    assert 0.85 <= np.mean(cover) <= 1.0, np.mean(cover)
    assert np.mean(power) >= 0.8, np.mean(power)


def test_toy_clamp_levels_off_and_pt_does_not():
    ref = reference(16, 16)
    rs = to_scalar(ref)
    pt = _fit([to_scalar(render("pt", width=16, height=16, spp=4, seed=k)) for k in range(32)], rs)
    clamp = _fit([to_scalar(render("pt-clamp", width=16, height=16, spp=4, seed=k)) for k in range(32)], rs)
    assert pt.bias2.low <= 0 <= pt.bias2.high and pt.verdict == "consistent with 1/k"
    assert clamp.bias2.low > 0 and clamp.verdict == "levels off at b^2"
    line = bias_message(clamp)
    assert "\n" not in line and "levels off" in line and "b^2 =" in line
    assert list(pt.ks) == [1, 2, 4, 8] and list(pt.n_groups) == [32, 16, 8, 4]


def test_streaming_function_and_refusals(tmp_path):
    rng = np.random.default_rng(3)
    imgs = [rng.normal(1, 1, (8, 8)) for _ in range(16)]
    sc = self_convergence(imgs, np.ones((8, 8)))
    assert sc.n == 16 and sc.to_dict()["bias2"]["low"] <= 0
    with pytest.raises(InputError, match="needs a reference"):
        self_convergence(imgs)
    with pytest.raises(InputError, match="at least 8"):
        self_convergence(imgs[:5], np.ones((8, 8)))
    with pytest.raises(ValueError, match="shape"):
        SelfConvergenceAccumulator(np.ones((8, 8))).add(np.ones((4, 4)))
