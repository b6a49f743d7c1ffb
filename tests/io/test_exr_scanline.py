"""The EXR fast path decodes exactly what OpenEXR decodes, and hands every other file to OpenEXR."""

import struct

import numpy as np
import OpenEXR
import pytest

import ese_toolkit.io.exr as exr
from ese_toolkit.errors import ReadError
from ese_toolkit.io import exr_scanline as fast
from ese_toolkit.io.exr import read_exr

_COMP = {"NO": OpenEXR.NO_COMPRESSION, "ZIPS": OpenEXR.ZIPS_COMPRESSION, "ZIP": OpenEXR.ZIP_COMPRESSION,
         "RLE": OpenEXR.RLE_COMPRESSION, "PIZ": OpenEXR.PIZ_COMPRESSION, "DWAA": OpenEXR.DWAA_COMPRESSION}
_TYPES = {"half": np.float16, "float": np.float32, "uint": np.uint32}


def _write(path, channels, *, compression="ZIP", **header):
    h = {"compression": _COMP[compression], "type": OpenEXR.scanlineimage, **header}
    with OpenEXR.File(h, {k: np.ascontiguousarray(v) for k, v in channels.items()}) as f:
        f.write(str(path))
    return path


def _slow(path, **kw):
    """read_exr with the fast path switched off: OpenEXR decodes everything."""
    saved = exr._read_fast
    exr._read_fast = lambda *a, **k: None
    try:
        return read_exr(path, **kw)
    finally:
        exr._read_fast = saved


def _same(a, b):
    assert (a.channels, a.layer, a.origin, a.pixel_type, a.compression) == (b.channels, b.layer, b.origin, b.pixel_type, b.compression)
    assert a.attributes == b.attributes
    assert len(a.planes) == len(b.planes)
    for x, y in zip(a.planes, b.planes):
        assert x.dtype == y.dtype and x.shape == y.shape and x.flags.c_contiguous
        assert x.tobytes() == y.tobytes()  # bit for bit, NaN payloads included


def _values(rng, shape, kind):
    if kind == "uint":
        return rng.integers(0, 2**31, shape, dtype=np.uint32)
    return rng.gamma(0.5, 2.0, shape).astype(_TYPES[kind])


@pytest.mark.parametrize("compression", ["NO", "ZIPS", "ZIP"])
@pytest.mark.parametrize("kind", ["half", "float", "uint"])
@pytest.mark.parametrize("shape", [(1, 1), (17, 5), (16, 33), (40, 8)])
def test_matches_openexr(tmp_path, rng, compression, kind, shape):
    ch = {c: _values(rng, shape, kind) for c in "RGB"}
    p = _write(tmp_path / "a.exr", ch, compression=compression)
    # ZIP is the fast path's; NO and ZIPS go to OpenEXR (and must say so)
    assert (fast.scanline_layout(p.read_bytes()) is not None) == (compression == "ZIP")
    a = read_exr(p)
    _same(a, _slow(p))
    assert a.compression == compression and a.pixel_type == kind


def test_mixed_types_nan_inf_and_a_chosen_layer(tmp_path, rng):
    h, w = 21, 13
    ch = {"ViewLayer.Combined.R": rng.random((h, w)).astype(np.float16),
          "ViewLayer.Combined.G": rng.random((h, w)).astype(np.float32),
          "ViewLayer.Combined.B": rng.random((h, w)).astype(np.float32),
          "ViewLayer.Depth.Z": rng.random((h, w)).astype(np.float32),
          "ViewLayer.Index.X": rng.integers(0, 9, (h, w), dtype=np.uint32)}
    ch["ViewLayer.Combined.G"][3, 4] = np.nan
    ch["ViewLayer.Combined.B"][0, 0] = np.inf
    p = _write(tmp_path / "m.exr", ch)
    _same(read_exr(p), _slow(p))
    _same(read_exr(p, layer="Depth", channels=("Z",)), _slow(p, layer="Depth", channels=("Z",)))
    _same(read_exr(p, layer="Index"), _slow(p, layer="Index"))
    with pytest.raises(ReadError, match="ViewLayer.Depth: Z"):
        read_exr(p, layer="Diffuse")


def test_incompressible_chunks_are_stored_raw(tmp_path, rng):
    """Random bits do not compress: OpenEXR stores such chunks as they are, and they must be read as such."""
    bits = rng.integers(0, 2**32, (37, 64), dtype=np.uint64).astype(np.uint32)
    x = (bits & np.uint32(0x3FFFFFFF)).view(np.float32)  # finite floats, incompressible mantissas
    p = _write(tmp_path / "r.exr", {"Y": x})
    data = p.read_bytes()
    lay = fast.scanline_layout(data)
    offsets = np.frombuffer(data, "<u8", count=3, offset=lay.table)
    sizes = [struct.unpack_from("<ii", data, int(o))[1] for o in offsets]
    assert sizes == [16 * 64 * 4, 16 * 64 * 4, 5 * 64 * 4]  # every chunk stored raw
    _same(read_exr(p), _slow(p))
    np.testing.assert_array_equal(fast.decode_scanlines(data, lay, ("Y",))["Y"].view(np.uint32), x.view(np.uint32))


def test_window_origin_and_line_order(tmp_path, rng):
    x = rng.random((19, 11)).astype(np.float32)
    win = (np.array([-3, 5], np.int32), np.array([7, 23], np.int32))
    p = _write(tmp_path / "w.exr", {"Y": x}, dataWindow=win, displayWindow=win, lineOrder=OpenEXR.DECREASING_Y)
    lay = fast.scanline_layout(p.read_bytes())
    assert lay is not None and lay.window == (-3, 5, 7, 23)
    a = read_exr(p)
    _same(a, _slow(p))
    assert a.origin == (-3, 5)
    np.testing.assert_array_equal(a.planes[0], x)


@pytest.mark.parametrize("compression", ["RLE", "PIZ", "DWAA", "ZIPS", "NO"])
def test_other_compressions_go_to_openexr(tmp_path, rng, compression):
    ch = {c: rng.random((18, 9)).astype(np.float32) for c in "RGB"}
    p = _write(tmp_path / "o.exr", ch, compression=compression)
    assert fast.scanline_layout(p.read_bytes()) is None
    a = read_exr(p)
    assert a.compression == compression  # (the OpenEXR path used to report "")
    _same(a, _slow(p))


def test_tiles_and_parts_go_to_openexr(tmp_path, rng):
    x = rng.random((20, 20)).astype(np.float32)
    tiled = tmp_path / "t.exr"
    tiles = OpenEXR.TileDescription()
    tiles.xSize = tiles.ySize = 8
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.tiledimage, "tiles": tiles}
    with OpenEXR.File(hdr, {"Y": x}) as f:
        f.write(str(tiled))
    parts = tmp_path / "p.exr"
    h = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File([OpenEXR.Part(dict(h, name="a"), {"Y": x}, "a"), OpenEXR.Part(dict(h, name="b"), {"Y": 2 * x}, "b")]) as f:
        f.write(str(parts))
    for p, layer in ((tiled, None), (parts, "b")):
        assert fast.scanline_layout(p.read_bytes()) is None
        _same(read_exr(p, layer=layer), _slow(p, layer=layer))


def _damaged(tmp_path, rng, how):
    x = rng.gamma(0.5, 1.0, (64, 32)).astype(np.float32)
    p = _write(tmp_path / "d.exr", {c: x for c in "RGB"})
    data = bytearray(p.read_bytes())
    lay = fast.scanline_layout(bytes(data))
    first = int(np.frombuffer(bytes(data), "<u8", count=1, offset=lay.table)[0])
    if how == "truncated":
        data = data[: len(data) // 2]
    elif how == "table":
        data[lay.table : lay.table + 8] = (10**9).to_bytes(8, "little")
    elif how == "line":
        data[first : first + 4] = (5).to_bytes(4, "little", signed=True)
    elif how == "inflate":
        data[first + 20 : first + 60] = bytes(40)
    q = tmp_path / f"{how}.exr"
    q.write_bytes(bytes(data))
    return q, lay


@pytest.mark.parametrize("how", ["truncated", "table", "line", "inflate"])
def test_damaged_files_get_openexrs_verdict(tmp_path, rng, how):
    q, lay = _damaged(tmp_path, rng, how)
    assert fast.decode_scanlines(q.read_bytes(), lay, ("R",)) is None
    try:
        want = _slow(q)
    except ReadError as exc:
        with pytest.raises(ReadError) as got:
            read_exr(q)
        assert str(got.value) == str(exc)
    else:  # OpenEXR recovers some damage (a rebuilt chunk table): so must we, through it
        _same(read_exr(q), want)


def test_not_exr_keeps_its_reason(tmp_path):
    p = tmp_path / "x.exr"
    p.write_bytes(b"P6\n1 1\n255\n\0\0\0")
    with pytest.raises(ReadError, match="no OpenEXR magic"):
        read_exr(p)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 15, 16, 17, 31, 32, 33, 100, 4097])
def test_unzip_reorder_is_openexrs_inverse(rng, n):
    """The C kernel and the numpy fallback against OpenEXR's two loops, written out literally."""
    s = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    t = bytearray(s)
    for i in range(1, n):
        t[i] = (t[i - 1] + t[i] - 128) & 0xFF
    half = (n + 1) // 2
    want = bytearray(n)
    want[0::2], want[1::2] = t[:half], t[half:]
    got = np.empty(n, np.uint8)
    fast.unzip_reorder(s, got)
    assert got.tobytes() == bytes(want)
    saved, fast._exr = fast._exr, None
    try:
        got2 = np.empty(n, np.uint8)
        fast.unzip_reorder(s, got2)
    finally:
        fast._exr = saved
    assert got2.tobytes() == bytes(want)


def test_large_files_do_not_pin_a_buffer(tmp_path, rng, monkeypatch):
    """A file above KEEP_BYTES is read into a buffer of its own (freed after), not kept by the thread."""
    import threading

    ch = {c: rng.random((40, 30)).astype(np.float32) for c in "RGB"}
    p = _write(tmp_path / "big.exr", ch)
    monkeypatch.setattr(fast, "KEEP_BYTES", 1000)
    monkeypatch.setattr(fast, "_LOCAL", threading.local())
    _same(read_exr(p), _slow(p))
    assert getattr(fast._LOCAL, "file", None) is None and getattr(fast._LOCAL, "lines", None) is None
    monkeypatch.setattr(fast, "KEEP_BYTES", 1 << 20)
    _same(read_exr(p), _slow(p))
    assert fast._LOCAL.file.size >= p.stat().st_size


@pytest.mark.parametrize("kind", ["half", "float", "uint"])
def test_numpy_fallback_matches_the_kernel(tmp_path, rng, monkeypatch, kind):
    """Without the C kernel (a build without it) the fast path gives the same bits, raw chunks included."""
    ch = {c: _values(rng, (37, 19), kind) for c in "RGB"}
    ch["Z"] = (rng.integers(0, 2**32, (37, 19), dtype=np.uint64).astype(np.uint32) & np.uint32(0x3FFFFFFF)).view(np.float32)
    p = _write(tmp_path / "f.exr", ch)
    with_c = read_exr(p, channels=("B", "R"))
    monkeypatch.setattr(fast, "_exr", None)
    _same(read_exr(p, channels=("B", "R")), with_c)
    _same(read_exr(p, channels=("Z",)), _slow(p, channels=("Z",)))


def test_scatter_lines_refuses_runs_that_do_not_fit():
    if fast._exr is None:
        pytest.skip("C kernel not built")
    plane = np.zeros((2, 4), np.float32)
    src = bytes(32)
    with pytest.raises(ValueError, match="does not fit"):
        fast._exr.scatter_lines(src, np.empty(32, np.uint8), (plane,), ((20, 16),), 0, 32, False)  # past the line
    with pytest.raises(ValueError, match="does not fit"):
        fast._exr.scatter_lines(src, np.empty(32, np.uint8), (plane,), ((0, 16),), 2, 32, False)  # past the plane
    fast._exr.scatter_lines(src, np.empty(32, np.uint8), (plane,), ((0, 16),), 1, 32, False)


def test_every_committed_render_reads_as_openexr_reads_it():
    """The Mitsuba, Cycles and LuxCore fixtures (and the odd ones): every layer, fast path against OpenEXR, bit for bit."""
    from pathlib import Path

    from ese_toolkit.io import read_layers

    root = Path(__file__).resolve().parents[2] / "fixtures"
    fast_files = 0
    for p in sorted(root.rglob("*.exr")):
        try:
            layers, _ = read_layers(p)
        except ReadError:
            continue  # the deliberately broken ones (tests/io/test_exr.py checks their reasons)
        fast_files += fast.scanline_layout(p.read_bytes()) is not None
        for key in layers:
            try:
                want = _slow(p, layer=key)
            except ReadError as exc:
                with pytest.raises(ReadError) as got:
                    read_exr(p, layer=key)
                assert str(got.value) == str(exc)
                continue
            _same(read_exr(p, layer=key), want)
    assert fast_files > 400  # Mitsuba, single-part Cycles and LuxCore renders take the fast path


def test_non_ascii_layer_names(tmp_path, rng):
    """UTF-8 layer and channel names (a German or French Blender) are named as OpenEXR names them."""
    ch = {f"Ansicht_é.Kombiniert.{c}": rng.random((9, 7)).astype(np.float32) for c in "RGB"}
    ch["Ansicht_é.Tiefe.Z"] = rng.random((9, 7)).astype(np.float32)
    p = _write(tmp_path / "u.exr", ch)
    assert fast.scanline_layout(p.read_bytes()) is not None
    a = read_exr(p, layer="Ansicht_é.Kombiniert")
    _same(a, _slow(p, layer="Ansicht_é.Kombiniert"))
    assert a.layer == "Ansicht_é.Kombiniert"
    _same(read_exr(p, layer="Ansicht_é.Tiefe", channels=("Z",)), _slow(p, layer="Ansicht_é.Tiefe", channels=("Z",)))
