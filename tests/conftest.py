"""Shared fixtures: seeded RNGs and small EXR render folders written on the fly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ese_toolkit.io import write_exr, write_sidecar

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20190710)


def make_folder(root: Path, *, n: int = 12, shape=(24, 32), sigma: float = 0.1, seed: int = 0, times: bool = True) -> Path:
    """``root/reference.exr`` (constant 0.5) and ``root/renders/r_XXX.exr`` = reference + N(0, sigma^2) per channel."""
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True, exist_ok=True)
    ref = np.full((*shape, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        p = root / "renders" / f"r_{i:03d}.exr"
        write_exr(p, ref + r.normal(0, sigma, (*shape, 3)))
        if times:
            write_sidecar(p, time_s=1.0 + 0.01 * i, spp=4)
    return root


@pytest.fixture
def render_folder(tmp_path: Path) -> Path:
    return make_folder(tmp_path / "set")


@pytest.fixture(autouse=True)
def _no_job_summary(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests run in GitHub Actions must not append to its job summary (``ese check``/``compare`` do when it is set)."""
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)


@pytest.fixture
def crashing_workers(monkeypatch: pytest.MonkeyPatch):
    """Pool workers whose OpenEXR reader crashes on chosen files (``tests/helpers/ese_crash_reader.py``)."""
    from ese_toolkit import parallel

    monkeypatch.syspath_prepend(str(Path(__file__).parent / "helpers"))
    monkeypatch.setattr(parallel, "WORKER_SETUP", ["ese_crash_reader:install"])
    parallel.shutdown()
    yield
    parallel.shutdown()
