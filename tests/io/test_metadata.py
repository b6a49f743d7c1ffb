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


# ------------------------------------------------------------------ issue 11: renderer conventions

from pathlib import Path

from ese_toolkit.io.metadata import METADATA_CONVENTIONS, parse_count, parse_seconds, parse_timecode, renderer_name


@pytest.mark.parametrize("text, seconds", [("00:00.36", 0.36), ("01:02:03.45", 3723.45), ("59:59.99", 3599.99), ("100:00:00.00", 360000.0)])
def test_blender_timecodes(text, seconds):
    assert parse_timecode(text) == pytest.approx(seconds, abs=1e-9)


@pytest.mark.parametrize("bad", ["0.36", "00:60.00", "1:02.3", "00:00.360", "00:00", "1.5 min", "", 0.36, None])
def test_blender_timecode_strict(bad):
    with pytest.raises(ValueError):
        parse_timecode(bad)


@pytest.mark.parametrize("bad", ["4 spp", "-4", "0", "nan", float("inf"), True, "4,0"])
def test_counts_strict(bad):
    with pytest.raises((ValueError, TypeError)):
        parse_count(bad)


@pytest.mark.parametrize("bad", ["1s", -1.0, float("nan"), True, "00:01.00"])
def test_seconds_strict(bad):
    with pytest.raises((ValueError, TypeError)):
        parse_seconds(bad)


def test_pbrt_and_toolkit_keys(tmp_path):
    m = render_metadata(tmp_path / "x.exr", {"renderTimeSeconds": 12.5, "samplesPerPixel": 64})
    assert (m.time_s, m.spp, m.source) == (12.5, 64, "header")
    m = render_metadata(tmp_path / "x.exr", {"ese_time_s": 1.0, "renderTimeSeconds": 9.0, "ese_spp": 4, "samplesPerPixel": 64})
    assert (m.time_s, m.spp) == (1.0, 4)  # registry order: the toolkit's own keys first


def test_cycles_samples_per_view_layer(tmp_path):
    h = {"RenderTime": "00:01.25", "cycles.ViewLayer.samples": "4", "cycles.Other.samples": "16"}
    assert render_metadata(tmp_path / "x.exr", h, layer="ViewLayer.Combined").spp == 4
    assert render_metadata(tmp_path / "x.exr", h, layer="Other.Combined").spp == 16
    assert render_metadata(tmp_path / "x.exr", h).spp is None  # several layers, none chosen: not guessed
    assert render_metadata(tmp_path / "x.exr", {"cycles.ViewLayer.samples": "4"}).spp == 4  # the only one
    assert render_metadata(tmp_path / "x.exr", h, layer="ViewLayer.Combined").time_s == 1.25


def test_unparseable_values_are_ignored_and_named(tmp_path):
    m = render_metadata(tmp_path / "x.exr", {"RenderTime": "1.5 min", "cycles.ViewLayer.samples": "four"})
    assert m.time_s is None and m.spp is None
    assert any("RenderTime='1.5 min'" in x for x in m.ignored) and any("cycles.ViewLayer.samples='four'" in x for x in m.ignored)
    # a later convention still fills in
    assert render_metadata(tmp_path / "x.exr", {"RenderTime": "bad", "renderTimeSeconds": 2.0}).time_s == 2.0


def test_fractional_spp_kept(tmp_path):
    p = tmp_path / "r.exr"
    write_sidecar(p, time_s=0.3)
    (tmp_path / "r.json").write_text('{"time_s": 0.299, "spp": 16.0574}')
    assert render_metadata(p).spp == pytest.approx(16.0574)


def test_renderer_names():
    assert renderer_name({"ese_algorithm": "pt"}) == "toy pt"
    assert renderer_name({"renderTimeSeconds": 1.0}) == "pbrt-v4"
    assert renderer_name({"capDate": "x"}) is None


def test_registry_documented():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "inputs.md").read_text(encoding="utf-8")
    for key, conv in METADATA_CONVENTIONS.items():
        row = next((ln for ln in doc.splitlines() if ln.startswith(f"| `{key}` |")), None)
        assert row is not None, f"{key} is not in the docs/inputs.md metadata table"
        assert conv.unit in row and conv.renderer.split(" (")[0] in row
