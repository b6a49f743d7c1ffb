"""ese_toolkit.io.transfer: which files are linear, and the sRGB decoding."""

import numpy as np
import pytest

from ese_toolkit.errors import InputError, ReadError
from ese_toolkit.io import read_image
from ese_toolkit.io.transfer import apply_transfer, check_transfer, encoding_of, srgb_to_linear

oiio = pytest.importorskip("OpenImageIO")


def test_srgb_eotf_matches_the_standard_and_openimageio():
    codes = np.arange(256) / 255.0
    mine = srgb_to_linear(codes)
    # IEC 61966-2-1, written out independently
    std = np.array([c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in codes])
    np.testing.assert_allclose(mine, std, rtol=1e-13, atol=0)
    # OpenImageIO's colour management (a LUT in OCIO's built-in config) on float pixels
    buf = oiio.ImageBuf(oiio.ImageSpec(256, 1, 1, "float"))
    buf.set_pixels(oiio.ROI(), codes.astype(np.float32).reshape(1, 256, 1))
    theirs = oiio.ImageBufAlgo.colorconvert(buf, "srgb_rec709_scene", "lin_rec709_scene").get_pixels(oiio.FLOAT).ravel()
    np.testing.assert_allclose(mine, theirs, atol=5e-5)
    assert np.all(np.diff(mine) > 0) and mine[0] == 0 and mine[-1] == 1
    assert srgb_to_linear(np.float32(0.5) * np.ones(3, np.float32)).dtype == np.float32


def _write(path, fmt, value=0.5):
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(4, 3, 3, fmt))
    out.write_image(np.full((3, 4, 3), value, np.float32))
    out.close()


@pytest.mark.parametrize(
    "name, fmt, linear",
    [("a.png", "uint8", False), ("a16.png", "uint16", False), ("a.tif", "uint8", False), ("a.jpg", "uint8", False),
     ("f.tif", "float", True), ("a.hdr", "float", True), ("a.pfm", "float", True)],
)
def test_which_files_are_linear(tmp_path, name, fmt, linear):
    _write(tmp_path / name, fmt)
    img = read_image(tmp_path / name)
    why = encoding_of(img)
    assert (why is None) == linear, (name, why, img.pixel_type, img.attributes.get("oiio:ColorSpace"))
    if not linear:
        with pytest.raises(ReadError, match="not linear.*--input-transfer srgb"):
            apply_transfer(img, None, what=name)


def test_apply_transfer_decodes_only_non_linear_files(tmp_path):
    _write(tmp_path / "a.png", "uint8", 0.5)
    _write(tmp_path / "f.tif", "float", 0.5)
    png, tif = read_image(tmp_path / "a.png"), read_image(tmp_path / "f.tif")
    code = round(0.5 * 255) / 255  # what the PNG stores
    np.testing.assert_allclose(apply_transfer(png, "srgb", what="a.png").pixels, srgb_to_linear(np.float32(code)), rtol=1e-6)
    np.testing.assert_allclose(apply_transfer(png, "linear", what="a.png").pixels, code, rtol=1e-6)
    assert apply_transfer(tif, "srgb", what="f.tif") is tif  # float files are never transformed
    assert apply_transfer(png, "srgb", what="a.png").attributes["ese:input_transfer"] == "srgb"


def test_check_transfer():
    assert check_transfer(None) is None and check_transfer("sRGB") == "srgb" and check_transfer("linear") == "linear"
    with pytest.raises(InputError, match="one of srgb, linear"):
        check_transfer("rec709")


def test_tags_decide_over_pixel_types():
    from ese_toolkit.io import Image

    px = np.zeros((1, 1, 3), np.float32)
    rgb = ("R", "G", "B")
    assert encoding_of(Image.from_pixels(px, rgb, pixel_type="uint")) is None  # EXR uint channels: ids and counts
    assert encoding_of(Image.from_pixels(px, rgb, pixel_type="uint16", attributes={"oiio:ColorSpace": "lin_rec709_scene"})) is None
    assert encoding_of(Image.from_pixels(px, rgb, pixel_type="float", attributes={"oiio:ColorSpace": "sRGB"})) == "float, colour space sRGB"
    assert encoding_of(Image.from_pixels(px, rgb, pixel_type="uint16")) == "16-bit (uint16), no colour space named"
