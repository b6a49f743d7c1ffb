"""``ese analyze --check``: the bias gate from the analysis' own decode, the same verdict as ``ese check``, check's exit code."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app

runner = CliRunner()
FIX = Path(__file__).resolve().parents[2] / "fixtures"


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.mark.parametrize(("folder", "code", "verdict"), [("cbox_path", 0, "unbiased"), ("luxcore/clamped", 1, "biased")])
def test_analyze_check_gives_checks_verdict_and_exit_code(tmp_path, folder, code, verdict):
    got = _run("analyze", FIX / folder, "--out", tmp_path / "a", "--check", "--no-plots", "--quiet", "--no-cache")
    assert got.exit_code == code, got.output
    assert any(line.startswith(verdict.upper() + ":") for line in got.output.splitlines())
    alone = _run("check", FIX / folder, "--out", tmp_path / "c", "--quiet")
    assert alone.exit_code == code
    a = json.loads((tmp_path / "a" / "check" / "verdict.json").read_text())
    c = json.loads((tmp_path / "c" / "verdict.json").read_text())
    assert a == c  # every field, every number
    assert (tmp_path / "a" / "summary.json").is_file()  # and the analysis is written as without --check
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    plain = _run("analyze", FIX / folder, "--out", tmp_path / "p", "--no-plots", "--quiet", "--no-cache")
    assert plain.exit_code == 0
    p = json.loads((tmp_path / "p" / "summary.json").read_text())
    s.pop("provenance"), p.pop("provenance")  # the date of the run
    assert s == p


def test_analyze_check_without_a_reference_is_one_line(tmp_path):
    got = _run("analyze", FIX / "cbox_ptracer" / "renders", "--out", tmp_path / "a", "--check", "--no-plots", "--quiet")
    assert got.exit_code == 2
    assert got.output.strip().count("\n") == 0 and "reference" in got.output
    assert "Traceback" not in got.output
