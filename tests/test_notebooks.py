"""The notebooks in notebooks/ execute top to bottom at CI scale (what ``pytest --nbmake notebooks`` does).

Each notebook checks its own claims with ``assert`` cells (the proxy follows the
closed form; MCMC has more low-frequency error than MC), so executing it is the test.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXPECTED = {"error_expectation.ipynb", "toy_mc_vs_mcmc.ipynb", "mitsuba_path_vs_ptracer.ipynb", "paper_luxcore.ipynb"}


def test_the_paper_notebooks_exist_with_a_scale_parameter():
    import nbformat

    assert EXPECTED <= {p.name for p in NOTEBOOKS}
    for p in NOTEBOOKS:
        nb = nbformat.read(p, as_version=4)
        params = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(params) == 1 and "PAPER_SCALE" in params[0].source and "ESE_PAPER_SCALE" in params[0].source, p.name
        assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), f"{p.name}: commit notebooks without outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    if path.name == "mitsuba_path_vs_ptracer.ipynb" and not (ROOT / "fixtures" / "cbox_ptracer" / "reference.exr").is_file():
        pytest.skip("fixtures/cbox_ptracer is missing")
    monkeypatch.setenv("ESE_PAPER_SCALE", "0")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    images = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert images >= 1, "the notebook displayed no figure"
