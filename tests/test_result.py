"""The result layer (ese_toolkit.result): every command's result has to_dict, messages, exit_code, save, one JSON writer."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ese_toolkit import analyze
from ese_toolkit._json import jsonable
from ese_toolkit.errors import InputError
from ese_toolkit.gates import check, compare
from ese_toolkit.result import EXIT_CODES, INCONCLUSIVE_POLICIES, Result


@pytest.fixture(scope="module")
def renders():
    rng = np.random.default_rng(20261218)
    ref = np.ones((16, 16))
    return ref, [ref + rng.normal(0, 0.2, ref.shape) for _ in range(24)]


def test_check_exit_codes_follow_the_verdict_and_the_policy(renders):
    ref, good = renders
    unbiased = check(good, ref)
    biased = check([x + 0.2 for x in good], ref)  # a shift of one noise sigma over 24 renders: far beyond any level
    assert isinstance(unbiased, Result) and unbiased.verdict == "unbiased" and biased.verdict == "biased"
    undecided = dataclasses.replace(unbiased, verdict="inconclusive")
    table = {(r.verdict, p): r.exit_code(inconclusive=p) for r in (unbiased, biased, undecided) for p in INCONCLUSIVE_POLICIES}
    assert table == {("unbiased", "fail"): 0, ("unbiased", "pass"): 0, ("biased", "fail"): 1, ("biased", "pass"): 1,
                     ("inconclusive", "fail"): 3, ("inconclusive", "pass"): 0}
    assert undecided.exit_code() == 3  # the default policy is "fail"
    assert set(EXIT_CODES) == {0, 1, 2, 3}
    with pytest.raises(InputError, match="inconclusive must be one of"):
        unbiased.exit_code(inconclusive="maybe")


def test_compare_exit_code_is_what_failed_says(renders):
    ref, good = renders
    rng = np.random.default_rng(7)
    base = analyze(good, ref, workers=1, examples=False)
    worse = analyze([ref + rng.normal(0, 0.4, ref.shape) for _ in range(24)], ref, workers=1, examples=False)
    reg = compare(base, worse, n_boot=500)
    ok = compare(base, base, n_boot=500)
    assert reg.verdict == "regression" and reg.exit_code() == 1
    assert ok.verdict == "pass" and ok.exit_code() == 0
    undecided = dataclasses.replace(ok, verdict="inconclusive")
    assert undecided.failed and undecided.exit_code() == 3  # the policy the result was made with
    assert dataclasses.replace(undecided, inconclusive="pass").exit_code() == 0 and undecided.exit_code(inconclusive="pass") == 0


def test_every_result_writes_its_json_as_before(renders, tmp_path):
    """One writer (Result.write_json) and the bytes each file always had: the analysis escapes non-ASCII, the gates do not."""
    ref, good = renders
    a = analyze(good, ref, workers=1, examples=False)
    out = a.save(tmp_path / "a", plots=False, report=False)
    assert (out / "summary.json").read_text() == json.dumps(jsonable(a.summary()), indent=2) + "\n"
    assert (out / "options.json").read_text() == json.dumps(jsonable(a.options), indent=2) + "\n"
    assert a.to_dict() == a.summary() and a.exit_code() == 0
    assert a.messages[0].startswith(f"{a.name}: E[MSE] = {a.expected_mse.value:.6g}")
    c = check(good, ref)
    p = c.save(tmp_path / "c")
    assert p["verdict"].read_text() == json.dumps(c.to_dict(), indent=2, ensure_ascii=False) + "\n" == c.to_json()
    text = Result.json_text(a, {"unit": "MSE\u00b7s", "x": float("nan")})
    assert json.loads(text) == {"unit": "MSE\u00b7s", "x": None} and "\\u00b7" in text


def test_analysis_is_frozen_with_independence_assessed_before_it_is_built(renders):
    """Duplicated renders: the built Analysis already says so (options, interval, messages); nothing can be set afterwards."""
    from ese_toolkit.independence import IndependenceWarning

    ref, good = renders
    with pytest.warns(IndependenceWarning, match="not independent"):
        a = analyze([good[0]] * 3 + good[1:6], ref, workers=1, examples=False)
    ind = a.options["independence"]
    assert ind["independent"] is False and ind["duplicate_groups"] == [["array_0000", "array_0001", "array_0002"]]
    assert a.expected_mse.reliable is False and ind["message"] in a.expected_mse.note and a.messages[-1] == ind["message"]
    b = analyze(good, ref, workers=1, examples=False)
    assert b.options["independence"]["independent"] is True and "independent" not in (b.expected_mse.note or "") and len(b.messages) == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.n = 3
