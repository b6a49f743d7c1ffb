"""`ese render toy`: the folder it writes, and one-line errors for bad arguments."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.render.toy import reference, render, run_seed

runner = CliRunner()


def _invoke(*args):
    return runner.invoke(app, ["render", "toy", *args])


def test_writes_the_folder_ese_analyze_reads(tmp_path):
    from ese_toolkit.io import discover_renders, read_image

    out = tmp_path / "toy"
    r = _invoke("--algorithm", "mcmc", "--runs", "3", "--spp", "2", "--width", "12", "--height", "8",
                "--seed", "5", "--out", str(out), "--workers", "1")
    assert r.exit_code == 0, r.output
    assert "wrote 3 mcmc renders" in r.stdout and "ese analyze" in r.stdout
    np.testing.assert_allclose(read_image(out / "reference.exr").pixels, reference(12, 8).astype(np.float32))
    names = sorted(p.name for p in (out / "renders").glob("*.exr"))
    assert names == ["mcmc_0000.exr", "mcmc_0001.exr", "mcmc_0002.exr"]
    for name in names:
        side = json.loads((out / "renders" / name).with_suffix(".json").read_text())
        assert side["spp"] == 2 and side["time_s"] >= 0
    img = read_image(out / "renders" / "mcmc_0002.exr").pixels
    np.testing.assert_array_equal(img, render("mcmc", width=12, height=8, spp=2, seed=run_seed(5, 2)).astype(np.float32))
    assert len(discover_renders(out).paths) == 3


def test_quiet_prints_nothing_and_overwrite_replaces(tmp_path):
    out = tmp_path / "toy"
    r = _invoke("--runs", "2", "--width", "4", "--height", "4", "--out", str(out), "--quiet", "--workers", "1")
    assert r.exit_code == 0 and r.output == ""
    r = _invoke("--runs", "2", "--width", "4", "--height", "4", "--out", str(out), "--quiet")
    assert r.exit_code == 2
    assert "not empty" in r.stderr and "--overwrite" in r.stderr
    r = _invoke("--runs", "1", "--algorithm", "pt-clamp", "--width", "4", "--height", "4", "--out", str(out),
                "--quiet", "--overwrite", "--workers", "1")
    assert r.exit_code == 0
    assert sorted(p.name for p in (out / "renders").iterdir()) == ["pt-clamp_0000.exr", "pt-clamp_0000.json"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--algorithm", "bdpt"], "algorithm must be one of"),
        (["--runs", "0"], "runs must be >= 1"),
        (["--spp", "-2"], "spp must be >= 1"),
        (["--width", "0"], "width must be >= 1"),
        (["--seed", "-1"], "seed must be"),
        (["--workers", "0"], "workers must be >= 1"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(tmp_path, args, message):
    r = _invoke(*args, "--out", str(tmp_path / "x"), "--quiet")
    assert r.exit_code == 2
    assert isinstance(r.exception, SystemExit)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ese: error:") and message in lines[0]
    assert "Traceback" not in r.output
    assert not (tmp_path / "x").exists()


def test_help_teaches_algorithms_and_layout():
    r = runner.invoke(app, ["render", "toy", "--help"])
    assert r.exit_code == 0
    for word in ("pt-clamp", "mcmc", "importance", "reference.exr", "renders/", "ese analyze"):
        assert word in r.output
