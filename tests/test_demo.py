import json

import numpy as np
import pytest

from ese_toolkit.demo import low_high_ratio, run_demo
from ese_toolkit.errors import InputError


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return run_demo(tmp_path_factory.mktemp("demo") / "d", runs=40, width=48, height=48, workers=2)


def test_demo_writes_everything(demo):
    out = demo.out
    for f in ("report.html", "ese.png", "table.csv", "pt/reference.exr", "mcmc/renders/mcmc_0000.exr", "analysis-pt/summary.json", "analysis-mcmc/ese.csv"):
        assert (out / f).is_file(), f
    s = json.loads((out / "analysis-pt" / "summary.json").read_text())
    assert s["n_renders"] == 40 and s["time_normalized"]
    assert list(demo.table.algorithm) == ["pt", "mcmc"]


def test_demo_shows_mcmc_error_at_low_frequencies(demo):
    pt, mcmc = demo.analyses
    r_pt, r_mcmc = low_high_ratio(pt), low_high_ratio(mcmc)
    assert 0.5 < r_pt < 2.0  # MC: flat
    assert r_mcmc > 3 * r_pt  # MCMC: correlated pixels, low-frequency error
    np.testing.assert_allclose(demo.table.rmse, [pt.rmse, mcmc.rmse])


def test_demo_refuses_foreign_folder(tmp_path):
    (tmp_path / "mine.txt").write_text("precious")
    with pytest.raises(InputError, match="not an ese demo folder"):
        run_demo(tmp_path, runs=4, width=16, height=16)
    assert (tmp_path / "mine.txt").read_text() == "precious"
