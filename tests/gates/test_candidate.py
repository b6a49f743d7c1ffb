"""compare's candidate bias check rides on the candidate's analysis: the numbers of ``check`` itself, one decode per file.

Independent computation: the bias check compare reports is compared, field by
field, with ``check(candidate, reference, alpha=alpha / 2)`` run on its own
(its own pass over the files), for 1 and 2 workers, luminance and RGB, a crop
and a biased candidate (which both must call biased: power on a 4 % bias).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from ese_toolkit import parallel
from ese_toolkit.errors import InputError
from ese_toolkit.gates import check, compare
from ese_toolkit.io import readers, write_exr


def _side(root: Path, name: str, *, spread: float, bias: float, seed: int, n: int = 20) -> Path:
    rng = np.random.default_rng(seed)
    ref = np.full((14, 18, 3), 0.5)
    ref[:, 9:] = (1.0, 0.6, 0.3)
    write_exr(root / "ref.exr", ref)
    (root / name).mkdir(exist_ok=True)
    for i in range(n):
        write_exr(root / name / f"r_{i:03d}.exr", ref * (1 + bias) + rng.gamma(0.5, spread, ref.shape) - 0.5 * spread)
    return root / name


@pytest.fixture(scope="module")
def sides(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cand")
    _side(root, "base", spread=0.2, bias=0.0, seed=1)
    _side(root, "cand", spread=0.2, bias=0.04, seed=2)
    _side(root, "fair", spread=0.25, bias=0.0, seed=3)
    return root


def _same_check(a, b) -> None:
    assert a.to_dict() == b.to_dict()
    for f in ("p_map", "p_adjusted", "t_map"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("color", ["luminance", "rgb"])
def test_riding_bias_check_is_check_itself(sides, workers, color):
    try:
        r = compare(sides / "base", sides / "cand", reference=sides / "ref.exr", workers=workers, color=color, n_boot=300, alpha=0.02)
    finally:
        parallel.shutdown()
    own = check(sides / "cand", sides / "ref.exr", alpha=0.01, color=color, workers=1)
    _same_check(r.bias, own)
    assert r.biased and own.verdict == "biased"


def test_riding_bias_check_on_a_crop_and_an_unbiased_candidate(sides):
    crop = (2, 3, 12, 9)
    r = compare(sides / "base", sides / "fair", reference=sides / "ref.exr", workers=1, crop=crop, n_boot=300)
    own = check(sides / "fair", sides / "ref.exr", alpha=0.005, crop=crop, workers=1)
    _same_check(r.bias, own)
    assert r.bias.verdict == own.verdict != "biased" and not r.biased


def test_each_candidate_file_is_decoded_once_also_on_two_workers(sides, tmp_path, monkeypatch):
    log = tmp_path / "decoded.txt"  # appended by this process and the forked workers alike
    inner = readers.READ_IMAGE_METHODS["OpenEXR"]

    def counting(path, **kw):
        with open(log, "a") as f:
            f.write(f"{Path(path).parent.name}/{Path(path).name}\n")
        return inner(path, **kw)

    parallel.shutdown()  # the workers fork after the patch
    monkeypatch.setitem(readers.READ_IMAGE_METHODS, "OpenEXR", counting)
    try:
        compare(sides / "base", sides / "cand", reference=sides / "ref.exr", workers=2, n_boot=300)
    finally:
        parallel.shutdown()
    opened = Counter(log.read_text().split())
    for side in ("cand", "base"):
        assert [opened[f"{side}/r_{i:03d}.exr"] for i in range(1, 20)] == [1] * 19, side
    assert opened["cand/r_000.exr"] <= 3  # + the layout's probe of the first render, per side and for the check's plan


def test_a_check_error_is_raised_after_the_analyses(sides, tmp_path):
    """Copies of one render: the analysis works, the check refuses them (a setup error); a baseline's own error comes first."""
    rng = np.random.default_rng(5)
    img = np.full((14, 18, 3), 0.5) + rng.normal(0, 0.05, (14, 18, 3))
    (tmp_path / "copies").mkdir()
    for i in range(6):
        write_exr(tmp_path / "copies" / f"r_{i}.exr", img)
    with pytest.raises(InputError) as own:
        check(tmp_path / "copies", sides / "ref.exr", alpha=0.005, workers=1)
    with pytest.raises(InputError) as got:
        compare(sides / "base", tmp_path / "copies", reference=sides / "ref.exr", workers=1, n_boot=300)
    assert str(got.value) == str(own.value)
    (tmp_path / "one").mkdir()
    write_exr(tmp_path / "one" / "r_0.exr", img)
    with pytest.raises(InputError, match="^baseline: need at least 2 renders"):
        compare(tmp_path / "one", tmp_path / "copies", reference=sides / "ref.exr", workers=1, n_boot=300)


def test_analyze_with_check_is_analyze_then_check_from_one_decode(sides, tmp_path, monkeypatch):
    import ese_toolkit as ese
    from ese_toolkit.gates.candidate import analyze_with_check

    an_own = ese.analyze(sides / "cand", sides / "ref.exr", workers=1, examples=False)
    ck_own = check(sides / "cand", sides / "ref.exr", alpha=0.02, workers=1)
    opened: Counter = Counter()
    inner = readers.READ_IMAGE_METHODS["OpenEXR"]

    def counting(path, **kw):
        opened[Path(path).name] += 1
        return inner(path, **kw)

    monkeypatch.setitem(readers.READ_IMAGE_METHODS, "OpenEXR", counting)
    an, ck = analyze_with_check(sides / "cand", sides / "ref.exr", alpha=0.02, workers=1, examples=False, cache_dir=tmp_path / "c")
    assert [opened[f"r_{i:03d}.exr"] for i in range(1, 20)] == [1] * 19
    _same_check(ck, ck_own)
    assert ck.verdict == "biased"
    np.testing.assert_array_equal(an.mse, an_own.mse)
    np.testing.assert_array_equal(an.sdpp_image, an_own.sdpp_image)
    opened.clear()
    an2, ck2 = analyze_with_check(sides / "cand", sides / "ref.exr", alpha=0.02, workers=1, examples=False, cache_dir=tmp_path / "c")
    assert not any(opened[f"r_{i:03d}.exr"] for i in range(1, 20))  # both from the cache: the rider's moments are in the entries
    _same_check(ck2, ck_own)
    with pytest.raises(InputError, match="needs a reference"):
        analyze_with_check(sides / "cand", None, workers=1)


def test_a_file_that_kills_the_decoder_is_skipped_by_both_with_its_signal(tmp_path, sides, crashing_workers):
    import signal

    rng = np.random.default_rng(8)
    ref = np.full((14, 18, 3), 0.5)
    ref[:, 9:] = (1.0, 0.6, 0.3)
    (tmp_path / "cand").mkdir()
    for i in range(20):
        name = "r_007_abort.exr" if i == 7 else f"r_{i:03d}.exr"
        write_exr(tmp_path / "cand" / name, ref * 1.04 + rng.gamma(0.5, 0.2, ref.shape) - 0.1)
    r = compare(sides / "base", tmp_path / "cand", reference=sides / "ref.exr", workers=2, n_boot=300)
    own = check(tmp_path / "cand", sides / "ref.exr", alpha=0.005, workers=2)
    why = f"decoder crashed (signal {int(signal.SIGABRT)})"
    assert ("r_007_abort.exr", why) in r.bias.skipped and ("r_007_abort.exr", why) in own.skipped
    assert r.n_candidate == 19
    _same_check(r.bias, own)
