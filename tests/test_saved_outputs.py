"""What ``Analysis.save`` writes: lossless per-output compression (the pixels are the arrays' float32 bits), the
tables written while the figures' child draws, and an error in the EXR thread reaching the caller."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from ese_toolkit import load
from ese_toolkit.analysis import analyze
from ese_toolkit.analysis import writes
from ese_toolkit.analysis.result import SAVED_COMPRESSION
from ese_toolkit.io import write_exr
from ese_toolkit.io.exr import WRITE_COMPRESSIONS
from ese_toolkit.plots import fork
from ese_toolkit.spectra import convention_of


def _channels(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {k: np.array(c.pixels) for k, c in f.channels().items()}, str(f.header()["compression"])


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


@pytest.mark.parametrize("compression", WRITE_COMPRESSIONS)
@pytest.mark.parametrize("shape", [(17, 33, 3), (40, 9), (1, 5, 1)])
def test_write_exr_is_lossless_in_every_compression(tmp_path, rng, compression, shape):
    x = rng.normal(0.0, 1.0, shape) * 10.0 ** rng.integers(-30, 30, shape)  # every exponent byte in use
    x.flat[:: 7] = 0.0  # runs (what RLE and ZIP find in a black background)
    x.flat[3] = np.nan
    x.flat[-1] = -np.inf
    write_exr(tmp_path / "a.exr", x, compression=compression)
    got, comp = _channels(tmp_path / "a.exr")
    assert comp.endswith(f"{compression}_COMPRESSION")
    planes = x if x.ndim == 3 else x[:, :, None]
    names = ("R", "G", "B") if planes.shape[2] == 3 else ("Y",)
    for i, n in enumerate(names):
        np.testing.assert_array_equal(got[n].view(np.uint32), _bits(planes[:, :, i]))  # bit for bit, NaN included


def test_write_exr_refuses_a_lossy_or_unknown_compression(tmp_path):
    for bad in ("DWAA", "PXR24", "zip", "B44"):
        with pytest.raises(ValueError, match="compression must be one of NO, RLE, ZIPS, ZIP, PIZ; got"):
            write_exr(tmp_path / "a.exr", np.zeros((2, 2)), compression=bad)


@pytest.fixture(scope="module")
def folder_analysis(tmp_path_factory):
    """An analysis of EXR files with a black border (zero renders there: RLE's case) and an RGB one."""
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("renders")
    ref = np.zeros((40, 56, 3))
    ref[6:-6, 8:-8] = rng.uniform(0.2, 1.0, (28, 40, 3))
    for i in range(8):
        r = ref.copy()
        r[6:-6, 8:-8] += rng.gamma(0.5, 0.1, (28, 40, 3)) - 0.05
        write_exr(root / f"r_{i:03d}.exr", r, attributes={"spp": 2})
    write_exr(root.parent / "ref.exr", ref)
    return {c: analyze(root, root.parent / "ref.exr", color=c, workers=1) for c in ("luminance", "rgb")}


@pytest.mark.parametrize("color", ["luminance", "rgb"])
def test_saved_exrs_hold_the_arrays_float32_bits_in_their_compression(folder_analysis, tmp_path, color):
    a = folder_analysis[color]
    a.save(tmp_path, plots=False)
    arrays = {"mean": a.mean_image, "std": a.std_image, "sdpp": a.sdpp_image, "mean_error": a.mean_error_image,
              "spectrum": convention_of(a.options["convention"]).display(a.power_image),
              **{f"error_{k}": v for k, v in a.examples.items()}}
    assert set(arrays) == set(SAVED_COMPRESSION)
    for name, arr in arrays.items():
        got, comp = _channels(tmp_path / f"{name}.exr")
        assert comp.endswith(f"{SAVED_COMPRESSION[name]}_COMPRESSION"), name
        planes = arr if arr.ndim == 3 else arr[:, :, None]
        names = ("R", "G", "B") if planes.shape[2] == 3 else ("Y",)
        assert sorted(got) == sorted(names)
        for i, n in enumerate(names):
            np.testing.assert_array_equal(got[n].view(np.uint32), _bits(planes[:, :, i]), err_msg=f"{name}.{n}")
    # the files ZIP wrote before this choice hold the same pixels: an independent ZIP copy of each
    for name, arr in arrays.items():
        write_exr(tmp_path / "zip.exr", arr, compression="ZIP")
        zipped, now = _channels(tmp_path / "zip.exr")[0], _channels(tmp_path / f"{name}.exr")[0]
        assert all(np.array_equal(zipped[k].view(np.uint32), now[k].view(np.uint32)) for k in now), name
    (tmp_path / "zip.exr").unlink()
    back = load(tmp_path)
    np.testing.assert_array_equal(back.mean_image, a.mean_image.astype(np.float32))
    np.testing.assert_array_equal(back.sdpp_image, a.sdpp_image.astype(np.float32))


def test_rle_keeps_the_black_border_small_and_no_is_a_copy(folder_analysis, tmp_path):
    a = folder_analysis["rgb"]
    a.save(tmp_path, plots=False)
    raw = a.mean_image.size * 4
    assert (tmp_path / "mean.exr").stat().st_size < 0.8 * raw  # ~45 % of the pixels are exactly 0
    assert (tmp_path / "spectrum.exr").stat().st_size > np.size(a.power_image) * 4  # stored as it is


def test_save_writes_the_same_files_with_and_without_the_fork(folder_analysis, tmp_path, monkeypatch):
    a = folder_analysis["luminance"]
    a.save(tmp_path / "forked")
    monkeypatch.setattr(fork, "can_fork", lambda: False)
    a.save(tmp_path / "here")
    names = sorted(p.name for p in (tmp_path / "here").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "forked").iterdir())
    assert {"mean.exr", "summary.json", "ese.png", "thumbnails.png", "report.html"} <= set(names)
    for n in names:
        if n not in ("report.html", "summary.json", "options.json"):  # those two carry the analysis' date only once
            assert (tmp_path / "here" / n).read_bytes() == (tmp_path / "forked" / n).read_bytes(), n
    assert (tmp_path / "here" / "summary.json").read_text() == (tmp_path / "forked" / "summary.json").read_text()


def test_an_error_writing_an_exr_reaches_the_caller(folder_analysis, tmp_path):
    a = folder_analysis["luminance"]
    (tmp_path / "std.exr").mkdir()  # OpenEXR cannot write a file there
    with pytest.raises(Exception, match="std.exr|Is a directory|Cannot open"):
        a.save(tmp_path, plots=False)
    assert (tmp_path / "mean.exr").is_file() and (tmp_path / "summary.json").is_file()


def test_alongside_runs_once_after_the_fork_and_before_this_process_part(monkeypatch):
    calls = []
    run = lambda part: calls.append(("run", list(part)))  # noqa: E731
    monkeypatch.setattr(fork, "can_fork", lambda: False)
    assert fork.run_split(["a", "b"], run, cost=lambda k: 1.0, alongside=lambda: calls.append("alongside")) is False
    assert calls == ["alongside", ("run", ["a", "b"])]


@pytest.mark.skipif(not fork.can_fork(), reason="needs os.fork and two usable cores")
def test_alongside_counts_in_the_split(tmp_path):
    """The side that runs ``alongside`` gets fewer items; the child's part leaves its files, this process' its own."""
    out = tmp_path
    parent = os.getpid()

    def run(part):
        for k in part:
            (out / f"{k}.{'child' if os.getpid() != parent else 'here'}").write_text("x")

    costs = {"a": 1.0, "b": 1.0, "c": 1.0, "d": 1.0}
    assert fork.run_split(list(costs), run, cost=costs.get, alongside=lambda: (out / "alongside").write_text(str(os.getpid())),
                          alongside_cost=2.0)
    assert (out / "alongside").read_text() == str(parent)
    child = sorted(p.stem for p in out.glob("*.child"))
    here = sorted(p.stem for p in out.glob("*.here"))
    assert sorted(child + here) == ["a", "b", "c", "d"] and len(child) == 3 and len(here) == 1


def test_the_cost_model_grows_with_the_image_only_for_image_figures():
    assert fork.kind_cost("thumbnails", 2.07) > 2 * fork.kind_cost("thumbnails", 0.0)
    assert fork.kind_cost("ese", 2.07) == fork.kind_cost("ese", 0.26) == fork.KIND_COST["ese"]
    assert writes.write_seconds({"mean": np.zeros((1080, 1920, 3)), "spectrum": np.zeros((1080, 1920))}) == pytest.approx(
        24.8832 * 0.0035 + 8.2944 * 0.0015)


# load(): the tables without pandas, the images on first use -----------------------------------------------------------

def test_load_reads_the_images_on_first_use_with_the_bits_saved(folder_analysis, tmp_path, monkeypatch):
    import ese_toolkit.io as io_mod
    from ese_toolkit.io import read_image

    a = folder_analysis["rgb"]
    a.save(tmp_path, plots=False)
    reads = []
    real = io_mod.read_image
    monkeypatch.setattr(io_mod, "read_image", lambda p, **kw: reads.append(Path(p).name) or real(p, **kw))
    b = load(tmp_path)
    assert reads == []  # nothing decoded yet: compare and convergence need no image
    np.testing.assert_array_equal(b.mse, a.mse)
    np.testing.assert_array_equal(b.radial, a.radial)
    assert b.expected_mse == a.expected_mse and b.files == a.files
    for name in ("mean", "std", "sdpp", "mean_error"):
        want = read_image(tmp_path / f"{name}.exr").pixels.astype(np.float64)
        np.testing.assert_array_equal(getattr(b, f"{name}_image"), want)
        np.testing.assert_array_equal(want, np.asarray(getattr(a, f"{name}_image"), dtype=np.float32))
    assert reads == ["mean.exr", "std.exr", "sdpp.exr", "mean_error.exr"]
    _ = b.mean_image, b.sdpp_image
    assert len(reads) == 4  # read once
    np.testing.assert_array_equal(b.power_image, convention_of(a.options["convention"]).stored(
        read_image(tmp_path / "spectrum.exr").pixels.astype(np.float64)[:, :, 0]))
    assert list(b.examples) == ["lowest", "median", "highest"]
    for k in b.examples:
        np.testing.assert_array_equal(b.examples[k], np.asarray(a.examples[k], dtype=np.float32).astype(np.float64))
    # the ensemble table as pandas read it before
    import pandas as pd

    df = pd.read_csv(tmp_path / "ese.csv")
    assert list(b.ese.columns) == list(df.columns)
    for c in df.columns:
        np.testing.assert_array_equal(b.ese[c].to_numpy(), df[c].to_numpy())
        assert b.ese[c].dtype == df[c].dtype


def test_the_csv_reader_gives_pandas_values(tmp_path, rng):
    import pandas as pd

    from ese_toolkit.analysis.saved import _read_columns
    from ese_toolkit.tables import write_csv

    x = np.concatenate([rng.random(2000), rng.normal(0, 1, 2000) * 10.0 ** rng.integers(-300, 300, 2000)])
    x[::17] = np.nan
    write_csv(tmp_path / "t.csv", {"file": [f"r,{i}.exr" for i in range(x.size)], "mse": x, "n": np.arange(x.size)})
    got, want = _read_columns(tmp_path / "t.csv"), pd.read_csv(tmp_path / "t.csv")
    np.testing.assert_array_equal(got["mse"], want["mse"].to_numpy())
    np.testing.assert_array_equal(got["mse"][~np.isnan(x)], x[~np.isnan(x)])  # the written values, exactly
    assert got["n"].dtype == np.int64 and got["file"].tolist() == want["file"].tolist()


def test_a_damaged_saved_image_is_one_readable_error(folder_analysis, tmp_path):
    from ese_toolkit.errors import InputError

    folder_analysis["luminance"].save(tmp_path, plots=False)
    (tmp_path / "std.exr").write_bytes(b"broken")
    b = load(tmp_path)
    np.testing.assert_array_equal(b.mean_image, load(tmp_path).mean_image)
    with pytest.raises(InputError, match="holds a damaged analysis: std.exr"):
        _ = b.std_image
    (tmp_path / "sdpp.exr").unlink()
    with pytest.raises(InputError, match="holds a damaged analysis: no sdpp.exr"):
        load(tmp_path)


def test_load_imports_no_pandas(folder_analysis, tmp_path):
    import subprocess
    import sys

    folder_analysis["luminance"].save(tmp_path, plots=False)
    code = f"import sys, ese_toolkit as e; a = e.load({str(tmp_path)!r}); a.mean_image; print('pandas' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
