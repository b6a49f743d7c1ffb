import pytest

from ese_toolkit.io import discover_renders, render_metadata, write_exr, write_sidecar
from ese_toolkit.errors import InputError
import numpy as np


def test_sources_in_order(tmp_path):
    p = tmp_path / "pt_sampleBudget_19_timeBudget_10.23.exr"
    assert render_metadata(p) == render_metadata(p).__class__(10.23, 19, "file name")
    assert render_metadata(p, {"renderTime": 2.5}).time_s == 2.5
    write_sidecar(p, time_s=1.5, spp=3)
    m = render_metadata(p, {"renderTime": 2.5})
    assert (m.time_s, m.spp, m.source) == (1.5, 3, "sidecar")


def test_unknown(tmp_path):
    m = render_metadata(tmp_path / "x.exr")
    assert m.time_s is None and m.spp is None


def test_discovery_folder_glob_list(tmp_path):
    for n in ("b.exr", "a.exr", "c.pfm"):
        write_exr(tmp_path / n, np.zeros((2, 2))) if n.endswith(".exr") else (tmp_path / n).write_bytes(b"x")
    (tmp_path / "notes.txt").write_text("hi")
    (tmp_path / "a.json").write_text("{}")
    s = discover_renders(tmp_path)
    assert [p.name for p in s.paths] == ["a.exr", "b.exr", "c.pfm"]
    assert [p.name for p in discover_renders(str(tmp_path / "*.exr")).paths] == ["a.exr", "b.exr"]
    assert [p.name for p in discover_renders([tmp_path / "b.exr", tmp_path / "a.exr"]).paths] == ["b.exr", "a.exr"]


def test_render_layout_folder(tmp_path):
    (tmp_path / "renders").mkdir()
    write_exr(tmp_path / "reference.exr", np.zeros((2, 2)))
    write_exr(tmp_path / "renders" / "r0.exr", np.zeros((2, 2)))
    s = discover_renders(tmp_path)
    assert s.reference == tmp_path / "reference.exr" and len(s.paths) == 1


@pytest.mark.parametrize("bad", ["/no/such/dir", "EMPTY", "/no/*.exr", []])
def test_discovery_errors(tmp_path, bad):
    if bad == "EMPTY":
        bad = tmp_path
    with pytest.raises(InputError):
        discover_renders(bad)
