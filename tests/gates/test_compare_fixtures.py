"""The committed Mitsuba Cornell-box fixtures pass `compare` against themselves (folder vs folder, folder vs saved analysis)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ese_toolkit.analysis import analyze
from ese_toolkit.gates import compare

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


@pytest.mark.parametrize("name", ["cbox_path", "cbox_ptracer", "cbox_path_spp8"])
def test_fixture_passes_compare_against_itself(name, tmp_path):
    folder = FIXTURES / name
    an = analyze(folder, workers=1, examples=False)
    an.save(tmp_path / "saved", plots=False, report=False)
    for other in (folder, tmp_path / "saved", an):
        r = compare(folder, other, workers=1, n_boot=1000)
        assert r.verdict == "pass" and r.ratio == pytest.approx(1.0, rel=1e-6), (name, other, r.messages)
        # the bias check ran on the renders (re-read for the saved and in-memory analyses) at alpha/2
        assert r.bias is not None and r.alpha_bias == r.alpha_ratio == 0.005, r.messages
        assert not r.biased, r.messages
        # nothing but the bias check's own "inconclusive" (check's calibration, not compare's) may fail the gate
        assert r.failed == (r.bias.verdict == "inconclusive"), r.messages
        if r.bias.verdict == "unbiased":
            assert not r.failed
