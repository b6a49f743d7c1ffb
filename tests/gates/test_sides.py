"""`compare` refuses sides analysed against different references, and records its inputs (ese_toolkit.gates.sides)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ese_toolkit import __version__
from ese_toolkit.analysis import analyze
from ese_toolkit.errors import InputError
from ese_toolkit.gates import compare
from ese_toolkit.gates.sides import check_references
from ese_toolkit.independence import pixel_digest
from ese_toolkit.io import write_exr


def _scene(root, name, level, *, n=16, seed=0, sigma=0.1):
    """A folder of renders of a constant image at ``level`` with its own reference.exr."""
    rng = np.random.default_rng(seed)
    d = root / name
    (d / "renders").mkdir(parents=True)
    ref = np.full((12, 12, 3), level)
    write_exr(d / "reference.exr", ref)
    for i in range(n):
        write_exr(d / "renders" / f"r_{i:03d}.exr", ref + rng.normal(0, sigma, ref.shape))
    return d


def test_different_references_are_refused_by_digest(tmp_path):
    a = _scene(tmp_path, "a", 0.5, seed=1)
    b = _scene(tmp_path, "b", 0.8, seed=2)  # another scene: same size, same noise, other reference
    with pytest.raises(InputError) as exc:
        compare(a, b, workers=1, n_boot=300)
    msg = str(exc.value)
    assert "\n" not in msg and "different references" in msg and "--allow-different-references" in msg
    assert str(a / "reference.exr") in msg and str(b / "reference.exr") in msg
    r = compare(a, b, workers=1, n_boot=300, allow_different_references=True)
    assert r.reference["verified"] and r.reference["by"] == "pixel digest"
    assert any("different references" in w for w in r.warnings) and any("different references" in m for m in r.messages)
    assert r.reference["baseline"]["digest"] != r.reference["candidate"]["digest"]
    with pytest.raises(InputError, match="allow_different_references"):
        compare(a, b, workers=1, n_boot=300, allow_different_references="yes")


def test_same_reference_pixels_at_another_path_pass_and_the_json_records_them(tmp_path):
    a = _scene(tmp_path, "a", 0.5, seed=1)
    b = _scene(tmp_path, "b", 0.5, seed=2)  # a copy of the same reference
    r = compare(a, b, workers=1, n_boot=300)
    ref = analyze(a, workers=1, examples=False).options["reference_digest"]
    d = r.to_dict()
    assert d["reference"]["verified"] is True and d["reference"]["digest"] == ref and not r.warnings
    assert d["inputs"]["baseline"] == {"path": str(a.resolve()), "kind": "renders", "input": d["inputs"]["baseline"]["input"],
                                       "renders_dir": str((a / "renders").resolve()), "n": 16}
    assert d["toolkit_version"] == __version__


def test_the_digest_is_of_the_decoded_reference():
    """The check compares what ``analyze`` records: the digest of the reference's decoded pixels, as pixel_digest computes it."""
    rng = np.random.default_rng(3)
    ref = np.full((8, 8), 0.5)
    an = analyze(ref + rng.normal(0, 0.1, (6, 8, 8)), ref, workers=1, examples=False)
    assert isinstance(an.options["reference_digest"], str) and len(an.options["reference_digest"]) == 32
    other = analyze(ref + 0.1 + rng.normal(0, 0.1, (6, 8, 8)), ref + 0.1, workers=1, examples=False)
    assert other.options["reference_digest"] != an.options["reference_digest"]
    assert pixel_digest(np.zeros((2, 2))) != pixel_digest(np.ones((2, 2)))


def _without_digest(an):
    return dataclasses.replace(an, options={k: v for k, v in an.options.items() if k != "reference_digest"})


def test_without_a_digest_path_and_size_decide_and_the_messages_say_unverified(tmp_path):
    a = _scene(tmp_path, "a", 0.5, seed=1)
    an_a = analyze(a, workers=1, examples=False)
    an_b = analyze(_scene(tmp_path, "b", 0.5, seed=2), workers=1, examples=False)
    msgs: list[str] = []
    rec = check_references(_without_digest(an_a), an_b, allow_different=False, messages=msgs)
    assert rec["verified"] is False and rec["by"] == "path and file size"
    assert len(msgs) == 1 and "could not be verified" in msgs[0] and "baseline's analysis records no reference digest" in msgs[0]
    # a reference file of another size, no digest: refused
    big = tmp_path / "big.exr"
    write_exr(big, np.random.default_rng(0).random((12, 12, 3)))
    an_c = analyze(a / "renders", big, workers=1, examples=False)
    with pytest.raises(InputError, match="different references"):
        check_references(_without_digest(an_a), _without_digest(an_c), allow_different=False, messages=[])
    r = compare(_without_digest(an_a), an_b, n_boot=300)
    assert any("could not be verified" in w for w in r.warnings) and r.reference["verified"] is False


def test_no_reference_on_either_side_is_not_a_reference_mismatch():
    rng = np.random.default_rng(4)
    a = analyze(0.5 + rng.normal(0, 0.1, (12, 8, 8)), workers=1, examples=False)
    b = analyze(0.9 + rng.normal(0, 0.1, (12, 8, 8)), workers=1, examples=False)
    r = compare(a, b, n_boot=300)
    assert r.reference["by"] == "none" and not r.reference["verified"]
    assert any("mean of its own renders" in m for m in r.messages)
    assert r.inputs["baseline"]["kind"] == "analysis" and r.inputs["baseline"]["path"] is None
    assert math.isfinite(r.ratio)


def test_analyses_made_hours_apart_warn_that_times_come_from_two_runs(tmp_path):
    a = analyze(_scene(tmp_path, "a", 0.5, seed=1), workers=1, examples=False)
    b = analyze(_scene(tmp_path, "b", 0.5, seed=2), workers=1, examples=False)
    timed = lambda an, spp, date: dataclasses.replace(  # noqa: E731
        an, time_s=np.full(an.n, 0.1 * spp), spp=np.full(an.n, float(spp)), options={**an.options, "date": date})
    old, new = "2026-12-10T08:00:00+00:00", "2026-12-18T12:00:00+00:00"
    r = compare(timed(a, 4, old), timed(b, 16, new), n_boot=300)
    assert r.equal_time and any("analysed 196 h before the candidate" in w for w in r.warnings), r.warnings
    r = compare(timed(a, 4, new), timed(b, 16, new), n_boot=300)
    assert r.equal_time and not any("analysed" in w for w in r.warnings)
    r = compare(timed(a, 4, old), timed(b, 4, new), n_boot=300)  # equal samples: the dates do not matter to the verdict
    assert not r.equal_time and not any("analysed" in w for w in r.warnings)
