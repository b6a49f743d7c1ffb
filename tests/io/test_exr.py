import numpy as np
import OpenEXR
import pytest

from ese_toolkit.errors import ReadError
from ese_toolkit.io import read_header, read_image, write_exr


def _write(path, channels, header=None):
    h = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **(header or {})}
    with OpenEXR.File(h, dict(channels)) as f:
        f.write(str(path))


@pytest.mark.parametrize("half", [False, True])
@pytest.mark.parametrize("shape", [(5, 7, 3), (4, 9, 1), (3, 3, 4)])
def test_roundtrip(tmp_path, rng, half, shape):
    x = rng.uniform(0, 4, shape)
    write_exr(tmp_path / "a.exr", x, half=half)
    img = read_image(tmp_path / "a.exr")
    want = x[..., :3] if shape[2] == 4 else x
    tol = 2e-3 if half else 1e-6
    np.testing.assert_allclose(img.pixels, want, rtol=tol)
    assert img.channels == {1: ("Y",), 3: ("R", "G", "B"), 4: ("R", "G", "B")}[shape[2]]


def test_blender_layers_default_and_choice(tmp_path, rng):
    ch = {f"ViewLayer.Combined.{c}": rng.random((4, 6)).astype("f") for c in "RGBA"}
    ch.update({f"ViewLayer.Normal.{c}": rng.random((4, 6)).astype("f") for c in "XYZ"})
    ch["ViewLayer.Depth.Z"] = rng.random((4, 6)).astype("f")
    _write(tmp_path / "b.exr", ch)
    img = read_image(tmp_path / "b.exr")
    assert img.layer == "ViewLayer.Combined" and img.channels == ("R", "G", "B")
    np.testing.assert_array_equal(img.pixels[..., 0], ch["ViewLayer.Combined.R"])
    z = read_image(tmp_path / "b.exr", layer="Depth", channels=("Z",))
    np.testing.assert_array_equal(z.pixels[..., 0], ch["ViewLayer.Depth.Z"])
    with pytest.raises(ReadError, match="ViewLayer.Normal: X,Y,Z"):
        read_image(tmp_path / "b.exr", layer="Diffuse")


def test_ambiguous_layers_are_listed(tmp_path, rng):
    ch = {f"{lay}.{c}": rng.random((2, 2)).astype("f") for lay in ("diffuse", "specular") for c in "RGB"}
    _write(tmp_path / "c.exr", ch)
    with pytest.raises(ReadError, match="diffuse, specular"):
        read_image(tmp_path / "c.exr")
    assert read_image(tmp_path / "c.exr", layer="specular").layer == "specular"


def test_multipart(tmp_path, rng):
    a = {c: rng.random((3, 4)).astype("f") for c in "RGB"}
    z = {"Z": rng.random((3, 4)).astype("f")}
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    parts = [OpenEXR.Part(dict(hdr, name="depth"), dict(z), "depth"), OpenEXR.Part(dict(hdr, name="beauty"), dict(a), "beauty")]
    with OpenEXR.File(parts) as f:
        f.write(str(tmp_path / "m.exr"))
    img = read_image(tmp_path / "m.exr")
    assert img.layer == "beauty"
    np.testing.assert_array_equal(img.pixels[..., 1], a["G"])
    assert read_image(tmp_path / "m.exr", layer="depth", channels=("Z",)).pixels.shape == (3, 4, 1)


def test_data_window_is_respected(tmp_path, rng):
    x = rng.random((3, 5)).astype("f")
    _write(tmp_path / "d.exr", {"Y": x}, {"dataWindow": (np.array([10, 20], np.int32), np.array([14, 22], np.int32)), "displayWindow": (np.array([0, 0], np.int32), np.array([63, 63], np.int32))})
    img = read_image(tmp_path / "d.exr")
    assert img.origin == (10, 20) and img.pixels.shape == (3, 5, 1)
    np.testing.assert_array_equal(img.pixels[..., 0], x)


def test_header_attributes(tmp_path):
    write_exr(tmp_path / "h.exr", np.zeros((2, 2)), attributes={"ese_spp": 8, "ese_time_s": 1.25})
    h = read_header(tmp_path / "h.exr")
    assert h["ese_spp"] == 8 and h["ese_time_s"] == pytest.approx(1.25)


@pytest.mark.parametrize("content", [b"", b"not an image at all", None])
def test_broken_files_raise_read_error_with_reason(tmp_path, rng, content):
    p = tmp_path / "bad.exr"
    if content is None:  # truncated good file
        write_exr(tmp_path / "good.exr", rng.random((64, 64, 3)))
        data = (tmp_path / "good.exr").read_bytes()
        content = data[: len(data) // 2]
    p.write_bytes(content)
    with pytest.raises(ReadError) as e:
        read_image(p)
    assert str(e.value) and "\n" not in str(e.value)


def test_missing_file():
    with pytest.raises(ReadError, match="no such file"):
        read_image("/nonexistent/x.exr")


@pytest.mark.parametrize("content, word", [(b"", "empty"), (b"ab", "2 bytes"), (b"GIF89a and more", "magic number")])
def test_non_exr_files_say_so(tmp_path, content, word):
    p = tmp_path / "x.exr"
    p.write_bytes(content)
    with pytest.raises(ReadError, match=word):
        read_image(p)
