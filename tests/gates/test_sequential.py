"""Sequential looks (ese_toolkit.gates.sequential): alpha spending, the state, refusals, calibration, the CLI."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.errors import InputError
from ese_toolkit.gates import check
from ese_toolkit.gates.sequential import (
    SPENDING,
    STATE_FILE,
    begin_look,
    load_state,
    new_state,
    next_look,
    record,
    render_files,
    save_state,
    spend,
    spent,
)
from ese_toolkit.io import write_exr

runner = CliRunner()


@pytest.mark.parametrize("name", sorted(SPENDING))
def test_spending_sums_to_at_most_alpha(name):
    alpha = 0.01
    shares = np.array([spend(k, alpha, spending=name) for k in range(1, 1001)])
    assert np.all(shares > 0) and np.all(np.diff(shares) < 0)  # every look gets some, later looks less
    assert all(spent(k, alpha, spending=name) <= alpha for k in (1, 2, 5, 100, 20000))
    assert spent(20000, alpha, spending=name) == pytest.approx(alpha, rel=1e-4)  # and the whole alpha is spent in the limit
    if name == "basel":  # alpha * 6 / (pi^2 k^2), by its formula
        assert shares[0] == pytest.approx(alpha * 6 / math.pi**2) and shares[2] == pytest.approx(alpha * 6 / (9 * math.pi**2))


def test_spend_validates():
    with pytest.raises(ValueError, match="spending"):
        spend(1, 0.01, spending="pocock")
    with pytest.raises(ValueError, match="look"):
        spend(0, 0.01)
    with pytest.raises(ValueError, match="alpha"):
        spend(1, 1.5)


def _files(n, tag="d"):
    return tuple((f"r{i:03d}.exr", f"{tag}{i}") for i in range(n))


def test_state_round_trip_and_growth(tmp_path):
    s = new_state("check", alpha=0.02, spending="geometric", settings={"tile": "auto", "channels": None})
    assert next_look(s, _files(4)) == (1, 0.01)
    s = record(s, _files(4), verdict="inconclusive", final=False)
    k, a = next_look(s, _files(9))
    assert (k, a) == (2, 0.005)
    s = record(s, _files(9), verdict="unbiased", final=True)
    save_state(s, tmp_path)
    back = load_state(tmp_path)
    assert back.to_dict() == s.to_dict()
    assert back.looks == 2 and back.decided and back.alpha_spent == pytest.approx(0.015)
    assert [lk.n_renders for lk in back.history] == [4, 9] and back.files == _files(9)
    assert load_state(tmp_path / "none") is None


def test_repeat_spends_nothing_and_rename_is_found():
    s = record(new_state("check", alpha=0.01), _files(4), verdict="inconclusive", final=False)
    assert next_look(s, _files(4)) == (1, spend(1, 0.01))  # the same set: look 1 again
    assert record(s, _files(4), verdict="inconclusive", final=False).looks == 1
    renamed = tuple((f"new_{n}", d) for n, d in _files(4)) + (("extra.exr", "x"),)
    assert next_look(s, renamed)[0] == 2  # same content under other names is still the same renders


def test_refuses_shrinking_or_changed_set_and_decided_sequence():
    s = record(new_state("check", alpha=0.01), _files(6), verdict="inconclusive", final=False)
    with pytest.raises(InputError, match=r"2 of its 6 are missing.*r004.exr"):
        next_look(s, _files(4))
    changed = _files(5) + (("r005.exr", "other"),)
    with pytest.raises(InputError, match="r005.exr"):
        next_look(s, changed + (("r006.exr", "d6"),))
    done = record(s, _files(8), verdict="biased", final=True)
    with pytest.raises(InputError, match="decided at look 2 .biased."):
        next_look(done, _files(12))
    assert next_look(done, _files(8)) == (2, spend(2, 0.01))  # a retried job repeats the decided look


def test_begin_look_refuses_changed_settings(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(1, 0.1, (10, 4, 4))
    plan = begin_look(tmp_path, x[:5], gate="check", alpha=0.01, settings={"tile": "auto"}, references=(np.ones((4, 4)),))
    save_state(record(plan.state, plan.files, verdict="inconclusive", final=False), tmp_path)
    assert begin_look(tmp_path, x, gate="check", alpha=0.01, settings={"tile": "auto"}, references=(np.ones((4, 4)),)).look == 2
    for kw, what in (({"alpha": 0.05}, "alpha"), ({"settings": {"tile": 4}}, "tile"), ({"references": (np.full((4, 4), 2.0),)}, "reference_digests")):
        args = {"gate": "check", "alpha": 0.01, "settings": {"tile": "auto"}, "references": (np.ones((4, 4)),), **kw}
        with pytest.raises(InputError, match=f"{what} was .* at look 1"):
            begin_look(tmp_path, x, **args)
    (tmp_path / STATE_FILE).write_text("{not json")
    with pytest.raises(InputError, match="damaged"):
        load_state(tmp_path)


def test_render_files_digest_content(tmp_path):
    a = np.arange(32.0).reshape(2, 4, 4)
    f1, f2 = render_files(a), render_files(a + [[[0.0]], [[1.0]]])
    assert f1[0] == f2[0] and f1[1][1] != f2[1][1]
    write_exr(tmp_path / "a.exr", a[0])
    write_exr(tmp_path / "b.exr", a[1])
    before = render_files(tmp_path)
    (tmp_path / "b.json").write_text('{"time_s": 1.0}')  # a sidecar is part of the render
    after = render_files(tmp_path)
    assert [n for n, _ in before] == ["a.exr", "b.exr"] and before[0] == after[0] and before[1] != after[1]


def _loops(loops, sizes, alpha, *, seed=11):
    """Loops of looks at growing nested sets of unbiased Gaussian renders, every look taken (a job that looks again
    whatever the verdict: the worst case for false alarms). Returns the loops with a false alarm at some look:
    naive (every look at alpha), sequential (look k at its share, through the library's state), and at look 1 alone."""
    rng = np.random.default_rng(seed)
    ref = np.ones((16, 16))
    naive = seq = first = 0
    for _ in range(loops):
        x = rng.normal(1.0, 0.3, (sizes[-1], 16, 16))
        state = new_state("check", alpha=alpha)
        nv, sv = [], []
        for n in sizes:
            files = render_files(x[:n])
            k, a = next_look(state, files)
            sv.append(check(x[:n], ref, alpha=a).verdict == "biased")
            nv.append(any(nv) or check(x[:n], ref, alpha=alpha).verdict == "biased")  # once alarmed, the loop counts
            state = record(state, files, verdict="biased" if sv[-1] else "unbiased", final=False)
        assert [lk.alpha_look for lk in state.history] == [spend(k, alpha) for k in (1, 2, 3)]
        naive, seq, first = naive + any(nv), seq + any(sv), first + nv[0]
    return naive, seq, first


def test_calibration_sequential_bounded_where_naive_inflates():
    # alpha = 0.2 so that 40 seeded loops of 3 looks separate the two: one look at alpha is calibrated,
    # three looks at alpha are not; spending alpha x 6/(pi^2 k^2) keeps the whole loop at alpha.
    from scipy.stats import binom

    loops, alpha = 40, 0.2
    naive, seq, first = _loops(loops, (16, 32, 64), alpha)
    top = binom.ppf(0.99, loops, alpha)  # 14 of 40: more is a rate above alpha (one-sided, 1%)
    assert first <= top  # one look: 8 of 40
    assert naive > top  # three looks at alpha: 20 of 40
    assert seq <= alpha * loops and seq < naive / 2  # three looks at their shares: 7 of 40


def _folder(root, x, start=0):
    root.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(x, start):
        write_exr(root / f"r_{i:03d}.exr", np.repeat(img[:, :, None], 3, axis=2))
    return root


def test_cli_two_looks_into_one_out(tmp_path):
    rng = np.random.default_rng(5)
    x = rng.exponential(1.0, (64, 16, 16))  # skewed: 12 renders are too few at alpha_1, 64 settle it at alpha_2
    ref = tmp_path / "reference.exr"
    write_exr(ref, np.ones((16, 16, 3)))
    d, out = tmp_path / "renders", tmp_path / "out"
    _folder(d, x[:12])
    r1 = runner.invoke(app, ["check", str(d), "-r", str(ref), "--out", str(out), "--sequential", "--json", str(tmp_path / "v.json")])
    assert r1.exit_code == 3, r1.output
    assert "sequential look 1 (12 renders), tested at alpha_look = 0.00608" in r1.output and "look 2 tests at 0.00152" in r1.output
    v1 = json.loads((out / "verdict.json").read_text())
    assert v1 == json.loads((tmp_path / "v.json").read_text())
    assert (v1["look"], v1["alpha_total"], v1["spending"]) == (1, 0.01, "basel")
    assert v1["alpha_look"] == pytest.approx(0.06 / math.pi**2) == v1["alpha"] == v1["alpha_spent"]
    _folder(d, x)  # render more into the same folder
    r2 = runner.invoke(app, ["check", str(d), "-r", str(ref), "--out", str(out), "--sequential"])
    assert r2.exit_code == 0, r2.output
    v2 = json.loads((out / "verdict.json").read_text())
    assert v2["verdict"] == "unbiased" and v2["look"] == 2 and v2["n_renders"] == 64
    assert v2["alpha_look"] == pytest.approx(0.06 / (4 * math.pi**2)) == v2["alpha"]
    assert v2["alpha_spent"] == pytest.approx(0.075 / math.pi**2) and [h["verdict"] for h in v2["sequential"]["history"]] == ["inconclusive", "unbiased"]
    # a decided sequence takes no further look; a shrunk set and changed settings are refused, each in one line
    _folder(d, np.concatenate([x, x[:1] + 0.5]))
    for args, what in ((["--sequential"], "decided at look 2"), (["--sequential", "--alpha", "0.05"], "alpha was 0.01 at look 1")):
        r = runner.invoke(app, ["check", str(d), "-r", str(ref), "--out", str(out), *args])
        assert r.exit_code == 2 and what in r.output and len(r.output.strip().splitlines()) == 1, r.output
    (d / "r_000.exr").unlink()
    r = runner.invoke(app, ["check", str(d), "-r", str(ref), "--out", str(out), "--sequential"])
    assert r.exit_code == 2 and "r_000.exr" in r.output and "sequence only grows" in r.output, r.output


def test_cli_compare_looks_into_save_dir(tmp_path):
    rng = np.random.default_rng(2)
    ref = tmp_path / "reference.exr"
    write_exr(ref, np.ones((16, 16, 3)))
    base = _folder(tmp_path / "base", rng.normal(1.0, 0.2, (24, 16, 16)))
    cand = _folder(tmp_path / "cand", rng.normal(1.0, 0.2, (24, 16, 16)))
    save, js = tmp_path / "seq", tmp_path / "c.json"
    args = ["compare", str(base), str(cand), "-r", str(ref), "--workers", "1", "--sequential", "--save-dir", str(save), "--json", str(js)]
    r = runner.invoke(app, args[:-4])
    assert r.exit_code == 2 and "--sequential needs --out DIR (or --save-dir DIR)" in r.output, r.output
    r1 = runner.invoke(app, args)
    assert r1.exit_code == 0 and r1.output.startswith("PASS"), r1.output
    v = json.loads(js.read_text())
    assert (v["look"], v["alpha_total"], v["spending"]) == (1, 0.01, "basel")
    assert v["alpha_look"] == pytest.approx(0.06 / math.pi**2) == v["alpha"]  # compare ran at the look's level
    assert v["alpha_ratio"] == pytest.approx(v["alpha_look"] / 2)  # split with the bias check as always
    state = load_state(save)
    assert state.gate == "compare" and state.files[0][0].startswith("baseline/") and len(state.files) == 48
    r2 = runner.invoke(app, args)  # a retried job: the same renders repeat look 1 and spend nothing
    assert r2.exit_code == r1.exit_code and "repeated, nothing more spent" in r2.output
    assert load_state(save).looks == 1
    assert state.decided and state.history[0].verdict == "pass"  # pass is final: more renders are refused
    _folder(cand, rng.normal(1.0, 0.2, (6, 16, 16)), start=24)
    r3 = runner.invoke(app, args)
    assert r3.exit_code == 2 and "decided at look 1 (pass)" in r3.output, r3.output


def test_outcome_final_verdicts():
    from types import SimpleNamespace as NS

    from ese_toolkit.gates.sequential import outcome

    assert outcome(NS(verdict="inconclusive")) == ("inconclusive", False)
    assert outcome(NS(verdict="unbiased")) == ("unbiased", True) and outcome(NS(verdict="biased")) == ("biased", True)
    cmp = lambda v, biased=False, inc=False: NS(verdict=v, biased=biased, is_inconclusive=inc or v == "inconclusive")  # noqa: E731
    assert outcome(cmp("pass")) == ("pass", True)
    assert outcome(cmp("inconclusive")) == ("inconclusive", False)
    assert outcome(cmp("pass", inc=True)) == ("pass + inconclusive bias check", False)  # the bias check may still settle
    assert outcome(cmp("regression", inc=True)) == ("regression + inconclusive bias check", True)  # a rejection is final
    assert outcome(cmp("inconclusive", biased=True)) == ("inconclusive + biased candidate", True)


def test_render_files_of_a_saved_analysis_are_its_pixel_digests(tmp_path):
    from ese_toolkit.analysis import analyze

    rng = np.random.default_rng(4)
    d = _folder(tmp_path / "runs", rng.normal(1.0, 0.2, (6, 16, 16)))
    an = analyze(d, np.ones((16, 16, 3)), workers=1, examples=False)
    an.save(tmp_path / "an", plots=False, report=False)
    saved = render_files(tmp_path / "an", prefix="baseline/")
    assert [n for n, _ in saved] == [f"baseline/r_{i:03d}.exr" for i in range(6)]
    assert [dg for _, dg in saved] == [f"pixels:{x}" for x in an.digests] == [dg for _, dg in render_files(an, prefix="baseline/")]
    assert len(set(saved)) == 6  # six different renders, six digests


def test_cli_compare_records_looks_in_out(tmp_path):
    rng = np.random.default_rng(2)
    ref = tmp_path / "reference.exr"
    write_exr(ref, np.ones((16, 16, 3)))
    base = _folder(tmp_path / "base", rng.normal(1.0, 0.2, (24, 16, 16)))
    cand = _folder(tmp_path / "cand", rng.normal(1.0, 0.2, (24, 16, 16)))
    out = tmp_path / "gate"
    r = runner.invoke(app, ["compare", str(base), str(cand), "-r", str(ref), "--workers", "1", "--sequential", "--out", str(out)])
    assert r.exit_code == 0, r.output
    v = json.loads((out / "verdict.json").read_text())
    assert v["look"] == 1 and v["alpha"] == pytest.approx(v["alpha_look"]) and load_state(out).looks == 1
