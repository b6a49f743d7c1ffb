"""Zero error is a valid result (issue 11, failure 3): figures say so, nothing crashes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit import plots
from ese_toolkit.analysis import analyze, load
from ese_toolkit.cli.app import app
from ese_toolkit.io import write_exr


def _equal_set(n=6, shape=(12, 18, 3)):
    ref = np.full(shape, 0.25)
    ref[..., 1] = 0.5
    return [ref.copy() for _ in range(n)], ref


@pytest.mark.parametrize("color", ["luminance", "rgb"])
def test_every_render_equal_to_the_reference(tmp_path, color):
    renders, ref = _equal_set()
    a = analyze(renders, ref, color=color, workers=1)
    assert a.expected_mse.value == 0.0 and a.rmse == 0.0 and np.all(a.mse == 0)
    assert np.all(a.radial == 0) and np.all(a.power_image == 0) and np.all(a.sdpp_image == 0)
    assert a.error_variance_sum == 0.0 and np.all(a.pair_sq_diff == 0)
    assert len(set(a.digests)) == 1  # identical pixels, identical digests
    out = a.save(tmp_path / "out")
    for k in plots.ANALYSIS_PLOTS:
        assert (out / f"{k}.png").is_file(), k
    fig = plots.plot_ese(a)
    assert fig.axes[0].get_yscale() == "linear"
    assert any(t.get_text() == plots.ZERO_NOTE for t in fig.axes[0].texts)
    assert plots.plot_mse(a).axes[0].get_yscale() == "linear"
    assert any(t.get_text() == plots.ZERO_NOTE for t in plots.plot_spectrum(a).axes[0].texts)
    back = load(out)
    assert back.expected_mse.value == 0.0 and back.digests == a.digests


def test_a_nonzero_set_keeps_log_axes():
    rng = np.random.default_rng(5)
    renders, ref = _equal_set()
    a = analyze([r + rng.gamma(0.3, 0.1, r.shape) for r in renders], ref, workers=1)
    assert plots.plot_ese(a).axes[0].get_yscale() == "log"
    assert not any(t.get_text() == plots.ZERO_NOTE for t in plots.plot_mse(a).axes[0].texts)


@pytest.mark.parametrize("flag", ["--no-plots", "--plots"])
def test_cli_on_a_zero_error_set_exits_0(tmp_path, flag):
    renders, ref = _equal_set()
    (tmp_path / "renders").mkdir()
    write_exr(tmp_path / "reference.exr", ref)
    for i, r in enumerate(renders):
        write_exr(tmp_path / "renders" / f"r_{i:02d}.exr", r)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["analyze", str(tmp_path / "renders"), "-r", str(tmp_path / "reference.exr"), "--out", str(out), "--workers", "1", flag])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "summary.json").read_text())["expected_mse"]["value"] == 0.0
    assert (out / "report.html").is_file()
