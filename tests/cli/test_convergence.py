"""``ese convergence`` through typer's CliRunner: outputs, and one line with exit 2 for bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import write_exr, write_sidecar

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _folder(root: Path, *, spp: int | None, n: int = 12, size=(8, 8), seed: int = 0) -> Path:
    """Renders = 0.5 + N(0, 0.2^2 / spp); sidecars with spp (and time) unless ``spp`` is None."""
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((*size, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        p = root / "renders" / f"r_{i:03d}.exr"
        write_exr(p, ref + r.normal(0, 0.2 / np.sqrt(spp or 1), ref.shape))
        if spp is not None:
            write_sidecar(p, time_s=0.01 * spp, spp=spp)
    return root


def test_fixtures_spp_series_writes_outputs(tmp_path):
    sets = [FIXTURES / f"cbox_path_spp{k}" for k in (1, 4, 16, 64)]
    r = _run("convergence", *sets, "--reference", FIXTURES / "cbox_path_spp1" / "reference.exr", "--out", tmp_path / "c", "--boot", 300, "--workers", 1)
    assert r.exit_code == 0, r.output
    assert r.output.startswith("beta = ") and "consistent with the 1/b rate" in r.output
    assert "measured/predicted" in r.output and "self-convergence" in r.output
    d = json.loads((tmp_path / "c" / "convergence.json").read_text())
    assert d["budget_axis"] == "spp" and [s["budget"] for s in d["sets"]] == [1, 4, 16, 64]
    assert (tmp_path / "c" / "convergence.csv").is_file() and (tmp_path / "c" / "convergence.png").is_file()


def test_time_axis_and_explicit_budgets(tmp_path):
    a, b = _folder(tmp_path / "a", spp=1, seed=1), _folder(tmp_path / "b", spp=8, seed=2)
    r = _run("convergence", a, b, "--out", tmp_path / "t", "--budget", "time", "--boot", 200, "--no-plots", "--no-self", "-q", "--workers", 1)
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "t" / "convergence.json").read_text())["budget_axis"] == "time"
    c, e = _folder(tmp_path / "c", spp=None, seed=3), _folder(tmp_path / "e", spp=None, seed=4)
    r = _run("convergence", c, e, "--out", tmp_path / "u", "--budgets", "1,8", "--boot", 200, "--no-plots", "--workers", 1)
    assert r.exit_code == 0, r.output
    assert [s["budget"] for s in json.loads((tmp_path / "u" / "convergence.json").read_text())["sets"]] == [1, 8]


@pytest.mark.parametrize(
    "case, message",
    [
        ("one set", "2 or more budgets"),
        ("mismatched sizes", "differ in size"),
        ("no budget metadata", "no spp or time"),
        ("same budget", "different budgets"),
        ("bad budgets", "--budgets must be numbers"),
        ("out inside input", "inside the input folder"),
        ("unknown method", "method"),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, case, message):
    a = _folder(tmp_path / "a", spp=1, seed=1)
    args = {
        "one set": [a],
        "mismatched sizes": [a, _folder(tmp_path / "b", spp=4, size=(8, 12))],
        "no budget metadata": [_folder(tmp_path / "c", spp=None), _folder(tmp_path / "d", spp=None, seed=5)],
        "same budget": [a, _folder(tmp_path / "e", spp=1, seed=6)],
        "bad budgets": [a, _folder(tmp_path / "f", spp=4), "--budgets", "1,x"],
        "out inside input": [a, _folder(tmp_path / "g", spp=4)],
        "unknown method": [a, _folder(tmp_path / "h", spp=4), "--method", "magic"],
    }[case]
    out = a / "conv" if case == "out inside input" else tmp_path / "out"
    r = _run("convergence", *args, "--out", out, "--workers", 1)
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("ese: error:") and message in lines[0], r.output
    assert "Traceback" not in r.output


def test_with_draws_an_earlier_result(tmp_path):
    a, b = _folder(tmp_path / "a", spp=1, seed=1), _folder(tmp_path / "b", spp=8, seed=2)
    r = _run("convergence", a, b, "--out", tmp_path / "first", "--boot", 200, "--no-plots", "--workers", 1)
    assert r.exit_code == 0, r.output
    r = _run("convergence", a, b, "--out", tmp_path / "second", "--boot", 200, "--with", tmp_path / "first", "--workers", 1)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "second" / "convergence.png").is_file()
    r = _run("convergence", a, b, "--out", tmp_path / "third", "--with", tmp_path / "nothing", "--workers", 1)
    assert r.exit_code == 2 and "no convergence.json" in r.output
