"""--crop X,Y,W,H: the numbers of the region, as a plain computation on the cropped arrays gives them (issue 19)."""

import json

import numpy as np
import pandas as pd
from typer.testing import CliRunner

from ese_toolkit.cli.app import app
from ese_toolkit.io import read_image, write_exr

runner = CliRunner()
W_LUM = np.array([0.212671, 0.715160, 0.072169])


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _folder(root, *, n=12, seed=0, bias_outside=1.0):
    """Renders of a varying reference; noise grows to the right, so a crop's E[MSE] differs from the whole image's."""
    r = np.random.default_rng(seed)
    (root / "renders").mkdir(parents=True)
    yy, xx = np.mgrid[0:24, 0:32]
    ref = np.stack([0.2 + 0.02 * xx, 0.3 + 0.01 * yy, 0.5 + 0 * xx], axis=-1)
    write_exr(root / "reference.exr", ref)
    for i in range(n):
        x = ref + r.normal(0, 1, ref.shape) * (0.02 + 0.004 * xx)[..., None]
        x[:, 24:] *= bias_outside  # outside the crop below
        write_exr(root / "renders" / f"r_{i:03d}.exr", x)
    return root


def test_crop_gives_the_plain_e_mse_of_the_region_and_is_recorded(tmp_path):
    d = _folder(tmp_path / "s")
    r = _run("analyze", d, "--crop", "4,2,16,12", "--out", tmp_path / "o", "--workers", 1, "--no-plots")
    assert r.exit_code == 0 and "16x12" in r.output, r.output
    ref = read_image(d / "reference.exr").pixels.astype(np.float64)[2:14, 4:20] @ W_LUM
    files = sorted((d / "renders").glob("*.exr"))
    plain = [float(np.mean((read_image(p).pixels.astype(np.float64)[2:14, 4:20] @ W_LUM - ref) ** 2)) for p in files]
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    np.testing.assert_allclose(pd.read_csv(tmp_path / "o" / "renders.csv").mse, plain, rtol=1e-6)
    np.testing.assert_allclose(s["expected_mse"]["value"], np.mean(plain), rtol=1e-6)
    assert s["width"] == 16 and s["height"] == 12 and s["provenance"]["crop"] == [4, 2, 16, 12]
    assert read_image(tmp_path / "o" / "mean.exr").pixels.shape == (12, 16, 3)
    whole = _run("analyze", d, "--out", tmp_path / "w", "--workers", 1, "--no-plots", "-q")
    assert whole.exit_code == 0
    assert json.loads((tmp_path / "w" / "summary.json").read_text())["expected_mse"]["value"] > 1.5 * np.mean(plain)  # the crop mattered


def test_check_and_compare_read_the_region(tmp_path):
    d = _folder(tmp_path / "b", bias_outside=1.2, seed=1)  # 20% too bright in columns 24..31 only
    r = _run("check", d, "--out", tmp_path / "o1")
    assert r.exit_code == 1, r.output
    r = _run("check", d, "--crop", "4,2,16,12", "--out", tmp_path / "o2", "--junit", tmp_path / "j.xml")
    assert r.exit_code == 0 and r.output.startswith("UNBIASED"), r.output
    v = json.loads((tmp_path / "o2" / "verdict.json").read_text())
    assert v["inputs"]["crop"] == [4, 2, 16, 12] and v["levels"][0]["n_elements"] == 16 * 12
    other = _folder(tmp_path / "c", seed=2)
    r = _run("compare", d, other, "--crop", "4,2,16,12", "--workers", 1, "--out", tmp_path / "cmp")
    assert r.exit_code == 0 and r.output.startswith("PASS"), r.output
    v = json.loads((tmp_path / "cmp" / "verdict.json").read_text())
    assert v["bias"]["inputs"]["crop"] == [4, 2, 16, 12] and v["bias"]["verdict"] == "unbiased"


def test_bad_crops_are_one_line(tmp_path):
    d = _folder(tmp_path / "s", n=4)
    for crop, words in (("1,2", "--crop must be X,Y,W,H"), ("30,2,16,12", "does not fit in the renders"), ("0,0,0,4", "width, height >= 1")):
        r = _run("analyze", d, "--crop", crop, "--out", tmp_path / "o", "--workers", 1, "--no-plots")
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and words in lines[0], (crop, r.output)


def test_convergence_reads_every_set_of_the_region(tmp_path):
    from ese_toolkit.io import write_sidecar

    sets = []
    for k, spp in enumerate((1, 4, 16)):
        r = np.random.default_rng(10 + k)
        root = tmp_path / f"spp{spp}"
        (root / "renders").mkdir(parents=True)
        ref = np.full((16, 20, 3), 0.5)
        write_exr(root / "reference.exr", ref)
        for i in range(12):
            x = ref + r.normal(0, 0.2 / np.sqrt(spp), ref.shape)
            x[:, 12:] += 0.3  # biased outside the crop: the whole image does not converge at 1/b
            write_exr(root / "renders" / f"r_{i:03d}.exr", x)
            write_sidecar(root / "renders" / f"r_{i:03d}.exr", time_s=0.01 * spp, spp=spp)
        sets.append(root)
    r = _run("convergence", *sets, "--crop", "2,2,8,10", "--out", tmp_path / "c", "--boot", 300, "--workers", 1, "--no-plots")
    assert r.exit_code == 0, r.output
    c = json.loads((tmp_path / "c" / "convergence.json").read_text())
    plain = [0.2**2 / spp for spp in (1, 4, 16)]  # luminance of i.i.d. channels: sum w_c^2 sigma^2
    w2 = float(np.sum(W_LUM**2))
    for row, p in zip(c["sets"], plain):
        assert row["low"] <= p * w2 <= row["high"] or abs(row["expected_mse"] / (p * w2) - 1) < 0.15, row
    assert c["beta"]["low"] < 1 < c["beta"]["high"] and c["self_convergence"]["verdict"] == "consistent with 1/k"  # the bias outside is not read
