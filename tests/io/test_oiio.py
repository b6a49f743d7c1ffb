import numpy as np
import pytest

from ese_toolkit.io import read_image


# RGBE (.hdr) shares one exponent per pixel: its error is relative to the brightest channel.
@pytest.mark.parametrize("ext, rtol, atol", [(".pfm", 1e-6, 0), (".tif", 1e-6, 0), (".hdr", 0, 3 / 128)])
def test_other_formats_through_openimageio(tmp_path, rng, ext, rtol, atol):
    import OpenImageIO as oiio

    x = rng.uniform(0.1, 3, (6, 5, 3)).astype(np.float32)
    p = str(tmp_path / f"x{ext}")
    out = oiio.ImageOutput.create(p)
    out.open(p, oiio.ImageSpec(5, 6, 3, "float"))
    out.write_image(x)
    out.close()
    img = read_image(p)
    assert img.channels == ("R", "G", "B")
    np.testing.assert_allclose(img.pixels, x, rtol=rtol, atol=atol)
