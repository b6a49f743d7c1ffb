"""``check`` on the shared stream: the same bits for 1 and 2 workers, the cache cold and warm, and Dask; a dying worker costs its chunk.

The renders are skewed and zero-inflated with a small bias in one corner,
so every family (tile levels, the image test, self-convergence, the
independence digests and pair differences) has non-trivial numbers to
compare. The merge happens in chunk order whatever runs the chunks, so
the numbers must be equal bit for bit, not to a tolerance.
"""

from __future__ import annotations

import dataclasses
import signal
from pathlib import Path

import numpy as np
import pytest

from ese_toolkit import parallel
from ese_toolkit.gates import check, pixel_moments, tile_means
from ese_toolkit.io import write_exr

SHAPE = (18, 22, 3)


def _folder(root: Path, names: list[str], seed: int = 5) -> Path:
    rng = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full(SHAPE, 0.5)
    write_exr(root / "reference.exr", ref)
    for nm in names:
        noise = rng.gamma(0.6, 0.3, SHAPE) * (rng.random(SHAPE[:2] + (1,)) < 0.8) - 0.144
        px = ref + noise
        px[:8, :8] *= 1.25  # a bias in one corner
        write_exr(root / "renders" / nm, px)
    return root


NAMES = [f"r_{i:03d}.exr" for i in range(36)]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return _folder(tmp_path_factory.mktemp("stream"), NAMES)


def _flat(x, name: str = "") -> dict:
    """Every field of a result (levels included) as name -> value; arrays as bytes, so NaN compares equal to NaN."""
    if dataclasses.is_dataclass(x):
        out = {}
        for f in dataclasses.fields(x):
            out.update(_flat(getattr(x, f.name), f"{name}.{f.name}"))
        return out
    if isinstance(x, (list, tuple)) and x and dataclasses.is_dataclass(x[0]):
        return {k: v for i, e in enumerate(x) for k, v in _flat(e, f"{name}[{i}]").items()}
    if isinstance(x, np.ndarray):
        return {name: (x.shape, x.dtype.str, x.tobytes())}
    return {name: repr(x)}


def _same(a, b, *, ignore: tuple[str, ...] = ()) -> None:
    fa, fb = _flat(a), _flat(b)
    for k in ignore:
        fa.pop(k, None), fb.pop(k, None)
    assert fa.keys() == fb.keys()
    assert [k for k in fa if fa[k] != fb[k]] == []


@pytest.fixture(scope="module")
def serial(folder):
    return check(folder, workers=1, alpha=0.05)


def test_the_gate_sees_the_bias_and_every_family_has_numbers(serial):
    """The fixture is not trivial: biased, with self-convergence and several levels measured."""
    assert serial.verdict == "biased" and serial.n == 36
    assert len(serial.levels) >= 3 and serial.image_p_value is not None
    assert any(m.startswith("self-convergence") for m in serial.messages)


def test_two_workers_and_the_cache_give_the_same_bits(folder, serial, tmp_path):
    _same(check(folder, workers=2, alpha=0.05), serial)
    cold = check(folder, workers=2, alpha=0.05, cache_dir=tmp_path / "c")
    assert any((tmp_path / "c").rglob("*.arr"))  # chunk entries or a prefix (the cache writes at checkpoints)
    _same(cold, serial)
    warm = check(folder, workers=1, alpha=0.05, cache_dir=tmp_path / "c")  # every chunk from the cache
    _same(warm, serial)


@pytest.mark.dask
def test_dask_gives_the_same_bits(folder, serial):
    pytest.importorskip("distributed")
    _same(check(folder, workers=2, dask="local", alpha=0.05), serial)


def test_chunked_moments_match_an_independent_computation(folder):
    """Chunks merged by Chan/Pébay against numpy on all renders at once; the pairs across chunk boundaries are kept."""
    from ese_toolkit.io import read_image

    pm = pixel_moments(folder, tile=1, also_tiles=(2, 4), skewness=True, workers=2, not_render=folder / "reference.exr")
    assert len(parallel.chunk_bounds(list(pm.names))) >= 3  # really chunked
    y = np.stack([read_image(folder / "renders" / nm).pixels.astype(np.float64) @ [0.212671, 0.715160, 0.072169] for nm in pm.names])[..., None]
    for k in (1, 2, 4):
        m, v, g = pm.at_tile(k)
        t = np.stack([tile_means(yi, k) for yi in y])
        np.testing.assert_allclose(m, t.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(v, t.var(axis=0, ddof=1), rtol=1e-9)
        c = t - t.mean(axis=0)
        n = len(y)
        g_ref = np.sqrt(n * (n - 1)) / (n - 2) * (c**3).mean(axis=0) / (c**2).mean(axis=0) ** 1.5
        np.testing.assert_allclose(g, g_ref, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(pm.pair_sq_diff, [np.sum((y[i + 1] - y[i]) ** 2) for i in range(len(y) - 1)], rtol=1e-12)


def test_a_killed_worker_costs_only_a_retry(tmp_path, crashing_workers):
    names = list(NAMES)
    names[13] = "r_013_killonce.exr"
    root = _folder(tmp_path / "k", names)
    got = check(root, workers=2, alpha=0.05)
    assert (root / "killed" / "r_013_killonce.exr").is_file()  # the worker really died
    assert got.n == 36 and got.skipped == ()
    _same(got, check(_folder(tmp_path / "c", names), workers=1, alpha=0.05), ignore=(".inputs",))


def test_a_file_that_kills_twice_is_skipped_with_its_signal(tmp_path, crashing_workers):
    names = list(NAMES)
    names[20] = "r_020_abort.exr"
    root = _folder(tmp_path / "a", names)
    got = check(root, workers=2, alpha=0.05)
    assert got.skipped == (("r_020_abort.exr", f"decoder crashed (signal {int(signal.SIGABRT)})"),)
    other = _folder(tmp_path / "b", names)
    (other / "renders" / "r_020_abort.exr").write_bytes(b"not an EXR")  # skipped for an ordinary reason: the same chunks
    base = check(other, workers=1, alpha=0.05)
    assert base.n == got.n == 35
    assert base.skipped[0][0] == "r_020_abort.exr"
    _same(got, base, ignore=(".skipped", ".messages", ".inputs"))


def test_cli_refuses_an_out_inside_the_input_before_reading_a_render(folder, monkeypatch):
    from typer.testing import CliRunner

    import ese_toolkit.gates.stream as stream
    from ese_toolkit.cli.app import app

    read = []
    monkeypatch.setattr(stream, "gate_moments", lambda *a, **k: read.append(1))
    r = CliRunner().invoke(app, ["check", str(folder), "--out", str(folder / "o"), "--workers", "2"])
    assert r.exit_code == 2 and "inside the input folder" in r.output
    assert read == [] and not (folder / "o").exists()


def test_rgb_mode_gives_the_same_bits_on_two_workers(folder):
    one = check(folder, workers=1, alpha=0.05, color="rgb")
    assert one.t_map.shape[2] == 3
    _same(check(folder, workers=2, alpha=0.05, color="rgb"), one)


def test_the_first_chunk_ships_no_first_image_and_a_render_put_before_it_recomputes_it(tmp_path):
    """The first chunk's first scalar image pairs with nothing, so its cache form leaves it out; that entry read for a
    chunk that is no longer first (a render was put before it) is damaged, not a silently missing pair; a cached run
    after such an insertion gives the bits of a run without cache, with every pair difference."""
    import dataclasses as dc

    from ese_toolkit.analysis.read import items_and_reference
    from ese_toolkit.analysis.stream import chunks_of
    from ese_toolkit.gates.stream import gate_chunk, gate_from_arrays, gate_to_arrays

    names = [f"r_{i:03d}.exr" for i in range(1, 30)]
    root = _folder(tmp_path / "set", names)
    items, _, _ = items_and_reference(root / "renders", None)
    chunk = chunks_of(items)[0]
    r = gate_chunk(chunk, levels=(1, 2), skewness=True, color="luminance", layer=None, channels=None, shape=SHAPE[:2], n_channels=None)
    d = gate_to_arrays(r, chunk)
    assert "first" not in d and "last" in d and r.first is not None
    back = gate_from_arrays(d, chunk)
    assert back is not None and back.first is None and np.array_equal(back.last, r.last)
    moved = type(chunk)(tuple(dc.replace(it, index=it.index + 1) for it in chunk.items))
    assert gate_from_arrays(d, moved) is None
    cache = tmp_path / "c"
    check(root, workers=1, alpha=0.05, cache_dir=cache)
    rng = np.random.default_rng(9)
    write_exr(root / "renders" / "r_000.exr", np.full(SHAPE, 0.5) + rng.gamma(0.6, 0.3, SHAPE) - 0.18)
    warm = check(root, workers=2, alpha=0.05, cache_dir=cache)
    _same(warm, check(root, workers=1, alpha=0.05))
    pm = pixel_moments(root / "renders", tile=1, workers=2, not_render=root / "reference.exr")
    assert len(pm.pair_sq_diff) == pm.n - 1 == 29 and np.all(np.isfinite(pm.pair_sq_diff))
