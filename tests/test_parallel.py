"""Local parallelism: chunking, bounded in-flight work, determinism, the fast per-render path."""

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.analysis import reduce as A
from ese_toolkit import parallel as P
from ese_toolkit import spectra as S
from ese_toolkit.spectra import power_spectrum, radial_average


def _square(x, *, k):
    return x * x + k


def test_map_chunks_keeps_order_and_window(monkeypatch):
    pulled = []

    def source():
        for i in range(40):
            pulled.append(i)
            yield i

    out = []
    for y in P.map_chunks(_square, source(), state={"k": 1}, workers=2, window=2):
        out.append(y)
        # never more than window * workers tasks ahead of what was handed on
        assert len(pulled) - len(out) <= 4
    assert out == [i * i + 1 for i in range(40)]


def test_chunk_bounds_depend_only_on_names():
    names = [f"r_{i:04d}.exr" for i in range(300)]
    b = P.chunk_bounds(names)
    assert [i for r in b for i in r] == list(range(300))
    assert all(P.MIN_CHUNK <= len(r) <= P.MAX_CHUNK for r in b[:-1])
    as_names = lambda bounds, ns: [tuple(ns[i] for i in r) for r in bounds]
    old = set(as_names(b, names))
    # appending: every chunk but the last is unchanged
    more = names + [f"r_{i:04d}.exr" for i in range(300, 330)]
    assert set(as_names(P.chunk_bounds(more), more)) >= set(as_names(b[:-1], names))
    # inserting one file: at most 2 chunks differ
    ins = sorted(names + ["r_0150b.exr"])
    new = set(as_names(P.chunk_bounds(ins), ins))
    assert len(old - new) <= 2


@pytest.mark.parametrize("shape", [(16, 16), (15, 22), (9, 17)])
@pytest.mark.parametrize("c", [1, 3])
def test_half_spectrum_path_equals_public_spectra(rng, shape, c):
    e = rng.normal(size=(*shape, c))
    p_half, radial = S.streaming_terms(e, "normalized")
    full = power_spectrum(e)
    np.testing.assert_allclose(S.full_from_streaming(p_half, shape[1], "normalized"), full, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(radial, radial_average(full), rtol=1e-12, atol=1e-15)


def test_shifted_moments_match_numpy(rng):
    xs = [(1e3 + rng.normal(0, 0.01, (5, 4, 3))).astype(np.float32) for _ in range(9)]
    acc = A.Shifted()
    for x in xs:
        acc.add(x)
    m = acc.moments()
    stack = np.stack(xs).astype(np.float64)
    np.testing.assert_allclose(m.mean, stack.mean(0), rtol=1e-14)
    np.testing.assert_allclose(m.variance, stack.var(0, ddof=1), rtol=1e-9)


def _folder(root, n, shape, seed=0):
    from ese_toolkit.io import write_exr, write_sidecar

    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    ref = np.full((*shape, 3), 0.5)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        p = root / "renders" / f"r_{i:03d}.exr"
        write_exr(p, ref + r.normal(0, 0.1, ref.shape))
        write_sidecar(p, time_s=1.0 + 0.01 * i, spp=4)
    return root


def test_results_identical_for_any_worker_count(tmp_path):
    folder = _folder(tmp_path / "s", 40, (20, 24))
    runs = [ese.analyze(folder, workers=w, examples=False) for w in (1, 2, 3)]
    for r in runs[1:]:
        for k in ("mse", "radial", "std_image", "mean_image", "sdpp_image", "power_image", "pair_index", "pair_sq_diff", "error_variance_sum", "digests"):
            np.testing.assert_array_equal(getattr(r, k), getattr(runs[0], k))
    # and equal (to rounding) to the straightforward computation
    ref = 0.5 * np.ones((20, 24, 3))
    from ese_toolkit.color import LUMINANCE
    from ese_toolkit.io import read_image

    y = np.stack([read_image(p).pixels.astype(np.float64) @ LUMINANCE for p in sorted((folder / "renders").glob("*.exr"))]) - ref @ LUMINANCE
    np.testing.assert_allclose(runs[0].mse, (y**2).mean(axis=(1, 2)), rtol=1e-12)  # raw MSE, time-normalised or not


def test_plain_script_without_main_guard_works(tmp_path):
    # Workers must not re-run a user's script (non-fork start methods re-import __main__).
    import subprocess
    import sys
    from pathlib import Path

    from ese_toolkit.io import write_exr

    for i in range(24):
        write_exr(tmp_path / f"r{i:02d}.exr", np.random.default_rng(i).normal(0.5, 0.1, (8, 8, 3)))
    script = tmp_path / "user_script.py"
    script.write_text(
        "import ese_toolkit as ese\n"
        f"r = ese.analyze({str(tmp_path)!r}, workers=2, examples=False)\n"
        "print('N', r.n)\n"
    )
    env = {**__import__("os").environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("N 24") == 1  # ran once, not once per worker
