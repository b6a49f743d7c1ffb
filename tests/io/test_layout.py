"""Issue 11: one channel layout per run, reference layers, output folders refused, labels, lossy storage, names."""

import json
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

import ese_toolkit as ese
from ese_toolkit.analysis.layout import LayoutWarning, resolve_layout
from ese_toolkit.analysis.read import Item
from ese_toolkit.errors import InputError
from ese_toolkit.io import read_image, read_layers, write_exr

RGB = ("R", "G", "B")


def _renders(rng, n, shape=(8, 8), c=3):
    return [np.abs(rng.normal(1.0, 0.3, shape + (c,))).astype(np.float32) for _ in range(n)]


def _folder(d, imgs, *, prefix="", names=None, **kw):
    d.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(imgs):
        ch = names or ([f"{prefix}{c}" for c in "RGBA"[: img.shape[2]]] if img.shape[2] > 1 else None)
        write_exr(d / f"r_{i:03d}.exr", img, channels=ch, **kw)
    return d


def _multipart(path, img, *, layer="ViewLayer.Combined", extra=True):
    """A Blender-style multipart file: one part per layer, named after it (channels ``layer.R`` ...)."""
    import OpenEXR

    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    chans = {f"{layer}.{c}": np.ascontiguousarray(img[:, :, i]) for i, c in enumerate("RGB")}
    chans[f"{layer}.A"] = np.ones(img.shape[:2], np.float32)
    parts = [OpenEXR.Part(hdr, chans, name=layer)]
    if extra:
        parts.append(OpenEXR.Part(dict(hdr), {"ViewLayer.Depth.Z": np.full(img.shape[:2], 3.0, np.float32)}, name="ViewLayer.Depth"))
    with OpenEXR.File(parts) as f:
        f.write(str(path))


def _emse(renders, ref):
    """E[MSE] of luminance errors by plain numpy (the independent computation)."""
    w = np.array([0.212671, 0.715160, 0.072169])
    y = lambda x: x[..., :3] @ w if x.shape[-1] >= 3 else x[..., 0]
    return float(np.mean([np.mean((y(r.astype(np.float64)) - y(ref)) ** 2) for r in renders]))


# ------------------------------------------------------------------ 1. one layout


def test_y_only_first_among_rgb_is_skipped_not_a_crash(tmp_path):
    rng = np.random.default_rng(1)
    imgs = _renders(rng, 6)
    ref = np.ones((8, 8, 3))
    d = _folder(tmp_path / "r", imgs)
    write_exr(d / "a_grey.exr", imgs[0][:, :, :1])  # first in name order, Y only
    write_exr(tmp_path / "ref.exr", ref)
    with pytest.warns(UserWarning, match="a_grey.exr"):
        a = ese.analyze(d, tmp_path / "ref.exr", workers=1, examples=False)
    assert a.n == 6 and [f for f, _ in a.skipped] == ["a_grey.exr"]
    assert "R,G,B" in a.skipped[0][1] and "Y" in a.skipped[0][1]
    assert a.expected_mse.value == pytest.approx(_emse(imgs, ref), rel=1e-6)


def test_y_only_later_is_skipped_not_accepted_silently(tmp_path):
    rng = np.random.default_rng(2)
    imgs = _renders(rng, 5)
    d = _folder(tmp_path / "r", imgs)
    write_exr(d / "z_grey.exr", imgs[0][:, :, :1])
    for reference in (None, np.ones((8, 8, 3))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = ese.analyze(d, reference, workers=1, examples=False)
        assert a.n == 5 and [f for f, _ in a.skipped] == ["z_grey.exr"]


def test_y_only_first_reference_less_is_one_line_not_broadcast(tmp_path):
    rng = np.random.default_rng(3)
    imgs = _renders(rng, 4)
    d = _folder(tmp_path / "r", imgs)
    write_exr(d / "a_grey.exr", imgs[0][:, :, :1])
    write_exr(d / "b_grey.exr", imgs[1][:, :, :1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = ese.analyze(d, workers=1, examples=False)  # the first usable render's layout: Y
    assert a.n == 2 and len(a.skipped) == 4 and all("no layer with channels Y" in r for _, r in a.skipped)


def test_array_channel_count_fixed_by_reference(tmp_path):
    rng = np.random.default_rng(4)
    imgs = _renders(rng, 5)
    mixed = [imgs[0][:, :, :1]] + imgs
    with pytest.warns(UserWarning, match="wrong channel count: 1, expected 3"):
        a = ese.analyze(mixed, np.ones((8, 8, 3)), workers=1, examples=False)
    assert a.n == 5


# ------------------------------------------------------------------ 2. output folders


def test_output_folder_as_renders_is_refused(tmp_path):
    rng = np.random.default_rng(5)
    d = _folder(tmp_path / "r", _renders(rng, 4))
    a = ese.analyze(d, np.ones((8, 8, 3)), workers=1, examples=False)
    out = a.save(tmp_path / "out", plots=False, report=False)
    with pytest.raises(InputError, match="output folder of ese-toolkit.*original render folder.*ese compare"):
        ese.analyze(out, np.ones((8, 8, 3)))
    from ese_toolkit.cli.app import app

    write_exr(tmp_path / "ref.exr", np.ones((8, 8, 3)))
    r = CliRunner().invoke(app, ["analyze", str(out), "--reference", str(tmp_path / "ref.exr"), "-o", str(tmp_path / "o2")])
    assert r.exit_code == 2 and "output folder" in r.output and "Traceback" not in r.output
    assert len([ln for ln in r.output.splitlines() if ln.startswith("ese: error")]) == 1
    # an incomplete output folder (no radial.npz: not a saved analysis either) is refused by the gates' reader too
    (out / "radial.npz").unlink()
    with pytest.raises(InputError, match="output folder"):
        ese.check(out, np.ones((8, 8, 3)))


# ------------------------------------------------------------------ 6/7. reference layer, provenance


def test_multilayer_renders_single_layer_reference(tmp_path):
    rng = np.random.default_rng(6)
    imgs = _renders(rng, 5)
    ref = np.ones((8, 8, 3))
    write_exr(tmp_path / "ref.exr", ref)  # unprefixed R,G,B
    single = _folder(tmp_path / "single", imgs)
    multi = tmp_path / "multi"
    multi.mkdir()
    for i, img in enumerate(imgs):
        _multipart(multi / f"r_{i:03d}.exr", img)
    base = ese.analyze(single, tmp_path / "ref.exr", workers=1, examples=False)
    for layer in (None, "ViewLayer.Combined"):
        a = ese.analyze(multi, tmp_path / "ref.exr", layer=layer, workers=1, examples=False)
        assert a.n == 5 and not a.skipped
        assert a.expected_mse.value == pytest.approx(base.expected_mse.value, rel=1e-12)
        assert a.options["layer"] == "ViewLayer.Combined" and a.options["channels"] == list(RGB)
        assert a.options["reference_layer"] == "" and a.options["reference_channels"] == list(RGB)
        prov = a.summary()["provenance"]
        assert prov["layer"] == "ViewLayer.Combined" and prov["reference_channels"] == list(RGB)
    # an explicit reference layer that is not there is one line
    with pytest.raises(InputError, match="unusable reference.*no layer 'Nope'"):
        ese.analyze(multi, tmp_path / "ref.exr", reference_layer="Nope", workers=1)


def test_cli_reference_layer_and_provenance(tmp_path):
    from ese_toolkit.cli.app import app

    rng = np.random.default_rng(7)
    imgs = _renders(rng, 4)
    d = _folder(tmp_path / "r", imgs)
    _multipart(tmp_path / "ref.exr", np.ones((8, 8, 3), np.float32), layer="Ref.Combined", extra=False)
    r = CliRunner().invoke(app, ["analyze", str(d), "-r", str(tmp_path / "ref.exr"), "-o", str(tmp_path / "o"), "--no-plots", "-q",
                                 "--workers", "1", "--reference-layer", "Ref.Combined"])
    assert r.exit_code == 0, r.output
    opts = json.loads((tmp_path / "o" / "options.json").read_text())
    summ = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert opts["layer"] == "" and opts["channels"] == list(RGB) and opts["reference_layer"] == "Ref.Combined"
    assert summ["provenance"]["reference_layer"] == "Ref.Combined"
    assert summ["estimators"]["error"].startswith("e_n = Y(render_n) - Y(reference)")


# ------------------------------------------------------------------ 8. labels


def test_labels_name_the_channels(tmp_path):
    rng = np.random.default_rng(8)
    imgs = _renders(rng, 4, c=4)
    d = _folder(tmp_path / "r", imgs)
    ref = np.ones((8, 8, 4))
    a = ese.analyze(d, ref, channels=["R"], workers=1, examples=False)
    assert a.options["quantity"] == "R" and "luminance" not in json.dumps(a.summary()["estimators"]["error"])
    assert a.expected_mse.value == pytest.approx(np.mean([np.mean((im[..., 0] - 1.0) ** 2) for im in imgs]), rel=1e-6)
    lum = ese.analyze(d, ref, workers=1, examples=False)
    assert lum.options["quantity"] == "luminance"


def test_rgba_luminance_refused_rgb_uses_all_four(tmp_path):
    rng = np.random.default_rng(9)
    imgs = _renders(rng, 4, c=4)
    d = _folder(tmp_path / "r", imgs)
    ref = np.ones((8, 8, 4))
    with pytest.raises(InputError, match="luminance is computed from R,G,B.*R,G,B,A.*--color rgb"):
        ese.analyze(d, ref, channels=list("RGBA"), workers=1)
    a = ese.analyze(d, ref, channels=list("RGBA"), color="rgb", workers=1, examples=False)
    assert a.options["quantity"] == "R,G,B,A"
    assert a.expected_mse.value == pytest.approx(np.mean([np.mean((im - 1.0) ** 2) for im in imgs]), rel=1e-6)


def test_normals_label_in_rgb_mode(tmp_path):
    rng = np.random.default_rng(10)
    imgs = _renders(rng, 4)
    d = _folder(tmp_path / "r", imgs, names=["ViewLayer.Normal.X", "ViewLayer.Normal.Y", "ViewLayer.Normal.Z"])
    kw = {"layer": "ViewLayer.Normal", "channels": ["X", "Y", "Z"], "workers": 1, "examples": False}
    with pytest.raises(InputError, match="X,Y,Z"):
        ese.analyze(d, **kw)
    a = ese.analyze(d, color="rgb", **kw)
    assert a.options["quantity"] == "X,Y,Z" and "(X,Y,Z)(render_n)" in a.options["error_form"]


def test_bgr_order_is_luminance_of_rgb(tmp_path):
    rng = np.random.default_rng(11)
    imgs = _renders(rng, 4)
    d = _folder(tmp_path / "r", imgs)
    ref = np.ones((8, 8, 3))
    a = ese.analyze(d, ref, channels=["B", "G", "R"], workers=1, examples=False)
    assert a.expected_mse.value == pytest.approx(_emse(imgs, ref), rel=1e-6)


def test_error_message_does_not_repeat_names(tmp_path):
    _multipart(tmp_path / "m.exr", np.ones((4, 4, 3), np.float32))
    groups, _ = read_layers(tmp_path / "m.exr")
    assert set(groups) == {"ViewLayer.Combined", "ViewLayer.Depth"}
    with pytest.raises(Exception) as exc:
        read_image(tmp_path / "m.exr", layer="Nope")
    assert "ViewLayer.Combined: A,B,G,R" in str(exc.value) and "ViewLayer.Combined/ViewLayer.Combined" not in str(exc.value)


# ------------------------------------------------------------------ 10. lossy storage


@pytest.mark.parametrize(
    "compression, half, warned",
    [("ZIP", False, False), ("DWAA", False, True), ("DWAB", True, True), ("PXR24", False, True), ("PXR24", True, False), ("B44", True, True), ("B44", False, False)],
)
def test_lossy_storage_one_warning(tmp_path, compression, half, warned):
    import OpenEXR

    rng = np.random.default_rng(12)
    imgs = _renders(rng, 3, shape=(16, 16))
    d = tmp_path / "r"
    d.mkdir()
    for i, img in enumerate(imgs):
        dt = np.float16 if half else np.float32
        hdr = {"compression": getattr(OpenEXR, f"{compression}_COMPRESSION"), "type": OpenEXR.scanlineimage}
        with OpenEXR.File(hdr, {c: np.ascontiguousarray(img[:, :, k], dt) for k, c in enumerate("RGB")}) as f:
            f.write(str(d / f"r_{i}.exr"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = ese.analyze(d, np.ones((16, 16, 3)), workers=1, examples=False)
    lossy = [w for w in caught if issubclass(w.category, LayoutWarning)]
    assert len(lossy) == (1 if warned else 0)
    if warned:
        assert "3 of 3 renders" in str(lossy[0].message) and compression in str(lossy[0].message)
    assert a.options["compression"] == {compression: 3}
    assert a.options["pixel_type"] == ("half" if half else "float")
    assert a.options["lossy_storage"] == (3 if warned else 0)


# ------------------------------------------------------------------ 5. metadata through the run


def test_blender_metadata_through_analyze(tmp_path):
    rng = np.random.default_rng(13)
    d = tmp_path / "cycles" / "spp4"
    d.mkdir(parents=True)
    for i, img in enumerate(_renders(rng, 3)):
        write_exr(d / f"r_{i}.exr", img, attributes={"RenderTime": f"00:0{i}.50", "cycles.ViewLayer.samples": "4"})
    a = ese.analyze(d, np.ones((8, 8, 3)), workers=1, examples=False, time_normalize=False)
    assert list(a.time_s) == [0.5, 1.5, 2.5] and list(a.spp) == [4, 4, 4]
    assert a.name == "Cycles (4 spp, spp4)"  # no Software key: Cycles alone


def test_unparseable_time_is_one_warning_not_a_guess(tmp_path):
    rng = np.random.default_rng(14)
    d = tmp_path / "r"
    d.mkdir()
    for i, img in enumerate(_renders(rng, 3)):
        write_exr(d / f"r_{i}.exr", img, attributes={"RenderTime": "1.5 min"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = ese.analyze(d, np.ones((8, 8, 3)), workers=1, examples=False)
    notes = [str(w.message) for w in caught if issubclass(w.category, LayoutWarning)]
    assert len(notes) == 1 and "RenderTime='1.5 min'" in notes[0]
    assert np.isnan(a.time_s).all() and a.options["time_normalized"] is False


# ------------------------------------------------------------------ 11. default names


def test_default_name_parent_child(tmp_path):
    rng = np.random.default_rng(15)
    d = _folder(tmp_path / "scene" / "rgba32", _renders(rng, 3))
    a = ese.analyze(d, np.ones((8, 8, 3)), workers=1, examples=False)
    assert a.name == "scene/rgba32"
    assert ese.analyze(d, np.ones((8, 8, 3)), workers=1, examples=False, name="mine").name == "mine"


def test_default_name_from_mitsuba_header(tmp_path):
    rng = np.random.default_rng(16)
    d = _folder(tmp_path / "x" / "renders", _renders(rng, 3), attributes={"ese_variant": "scalar_rgb", "ese_integrator": "path", "ese_spp": 4})
    assert ese.analyze(d, np.ones((8, 8, 3)), workers=1, examples=False).name == "Mitsuba 3 path (4 spp, renders)"


def test_resolve_layout_arrays_luminance_needs_three_or_one():
    items = [Item(0, "a", array=np.zeros((2, 2, 4)))]
    with pytest.raises(InputError, match="luminance"):
        resolve_layout(items, None)
    assert resolve_layout(items, None, color="rgb").n_channels == 4


def test_storage_sample_beyond_the_cap(tmp_path, monkeypatch):
    import ese_toolkit.analysis.layout as lay

    rng = np.random.default_rng(17)
    d = _folder(tmp_path / "r", _renders(rng, 6))
    monkeypatch.setattr(lay, "STORAGE_SAMPLE", 3)
    items = [Item(i, p.name, path=p) for i, p in enumerate(sorted(d.iterdir()))]
    out = lay.resolve_layout(items, None)
    assert out.compression == (("ZIP", 6),)  # 3 headers read, counted over all 6 renders (issue 19: not "ZIP: 24" for 40)
