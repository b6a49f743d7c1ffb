"""The Mitsuba 3 adapter: folder layout, float32 EXR, sidecars, seeds, and errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import read_header, read_image

runner = CliRunner()
SMALL = ["--width", "16", "--height", "16", "--spp", "2", "--variant", "scalar_rgb", "--workers", "2", "--quiet"]


def _ese(*args: str):
    return runner.invoke(app, ["render", "mitsuba", *args])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    pytest.importorskip("mitsuba", reason="needs the mitsuba extra: pip install -e '.[mitsuba]'")
    out = tmp_path_factory.mktemp("mi") / "cbox"
    res = _ese("--out", str(out), "--runs", "2", "--seed", "0", "--reference-spp", "64", *SMALL)
    assert res.exit_code == 0, res.output
    return out


def test_folder_layout_float32_and_sidecars(rendered):
    paths = sorted((rendered / "renders").glob("*.exr"))
    assert [p.name for p in paths] == ["path_0000.exr", "path_0001.exr"]
    for p in paths:
        im = read_image(p)
        assert im.pixels.shape == (16, 16, 3) and im.pixels.dtype == np.float32
        assert np.isfinite(im.pixels).all() and im.pixels.mean() > 0
        side = json.loads(p.with_suffix(".json").read_text())
        assert side["spp"] == 2 and side["time_s"] > 0
        head = read_header(p)
        assert int(head["ese_spp"]) == 2 and float(head["ese_time_s"]) == pytest.approx(side["time_s"])
    ref = read_image(rendered / "reference.exr").pixels
    assert ref.shape == (16, 16, 3) and ref.dtype == np.float32
    meta = json.loads((rendered / "mitsuba.json").read_text())
    assert meta["variant"] == "scalar_rgb" and meta["rfilter"] == "box" and meta["reference_spp"] == 64
    # The 64-spp reference is closer to each run's mean than the runs are to each other.
    a, b = (read_image(p).pixels.astype(np.float64) for p in paths)
    assert np.mean((a - ref) ** 2) < np.mean((a - b) ** 2)


def test_distinct_seeds_differ_and_a_seed_reproduces(rendered, tmp_path):
    a, b = (read_image(p).pixels for p in sorted((rendered / "renders").glob("*.exr")))
    assert not np.array_equal(a, b)
    # Seed 1 alone must give exactly run 1 of the seed-0 folder (run k uses seed + k).
    out = tmp_path / "again"
    res = _ese("--out", str(out), "--runs", "1", "--seed", "1", "--reference", str(rendered / "reference.exr"), *SMALL)
    assert res.exit_code == 0, res.output
    again = read_image(out / "renders" / "path_0000.exr").pixels
    np.testing.assert_array_equal(again, b)
    assert (out / "reference.exr").read_bytes() == (rendered / "reference.exr").read_bytes()


def test_refuses_to_overwrite_and_rejects_bad_options(rendered):
    res = _ese("--out", str(rendered), "--runs", "1", *SMALL)
    assert res.exit_code == 2 and "--overwrite" in res.output and "Traceback" not in res.output
    res = _ese("--out", str(rendered / "x"), "--integrator", "bdpt", *SMALL)
    assert res.exit_code == 2 and "integrator must be one of" in res.output
    res = _ese("--out", str(rendered / "y"), "--reference", str(rendered / "renders" / "nope.exr"), *SMALL)
    assert res.exit_code == 2 and "no such reference" in res.output
    small = [a if a != "16" else "8" for a in SMALL]
    res = _ese("--out", str(rendered / "z"), "--reference", str(rendered / "reference.exr"), *small)
    assert res.exit_code == 2 and "16 x 16" in res.output and not (rendered / "z").exists()


def test_xml_scene_gets_box_filter_size_and_integrator(tmp_path):
    pytest.importorskip("mitsuba", reason="needs the mitsuba extra")
    from ese_toolkit.render.mitsuba import render_mitsuba
    from ese_toolkit.render.mitsuba_scene import edit_xml as _edit_xml

    scene = tmp_path / "scene.xml"
    scene.write_text(
        """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="3"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0,0,4" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="64"/>
      <rfilter type="gaussian"/></film>
  </sensor>
  <emitter type="constant"><rgb name="radiance" value="1.0"/></emitter>
  <shape type="sphere"><bsdf type="diffuse"/></shape>
</scene>
"""
    )
    text = _edit_xml(scene, integrator="direct", max_depth=8, width=8, height=6, rfilter="box")
    assert 'type="gaussian"' not in text and '<rfilter type="box"' in text and 'type="direct"' in text
    out = render_mitsuba(tmp_path / "out", scene=scene, integrator="direct", runs=2, spp=1, width=8, height=6,
                         reference_spp=16, variant="scalar_rgb", workers=1, progress=False)
    im = read_image(out / "renders" / "direct_0001.exr").pixels
    assert im.shape == (6, 8, 3)
    # Against a white sky the diffuse sphere is darker than the background pixels.
    ref = read_image(out / "reference.exr").pixels
    assert ref[3, 4].mean() < ref[0, 0].mean()


def test_seed_stride_keeps_sampler_seeds_disjoint():
    from ese_toolkit.render.mitsuba import _seed_stride

    for w, h in [(64, 64), (48, 48), (16, 16), (64, 16), (33, 7)]:
        m = _seed_stride(w, h)
        blocks = -(-w // 32) * -(-h // 32) * 32 * 32
        assert m * w * h >= blocks  # run k's sampler seeds [k m W H, k m W H + blocks) never meet run k+1's
    assert _seed_stride(64, 64) == 1 and _seed_stride(48, 48) == 2 and _seed_stride(16, 16) == 4


def test_without_mitsuba_one_line_and_exit_2(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "mitsuba", None)  # makes `import mitsuba` raise ImportError
    res = _ese("--out", str(tmp_path / "o"), "--quiet")
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "pip install 'ese-toolkit[mitsuba]'" in lines[0]
    assert not (tmp_path / "o").exists()
