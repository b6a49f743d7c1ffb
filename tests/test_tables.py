"""write_csv writes what pandas' to_csv writes, without pandas."""

import numpy as np
import pandas as pd
import pytest

from ese_toolkit.tables import write_csv


@pytest.mark.parametrize("seed", range(6))
def test_equals_pandas_to_csv(tmp_path, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 30))
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    x[rng.random(n) < 0.2] = np.nan
    x[rng.random(n) < 0.05] = -np.inf
    cols = {
        "file": [f"r{i}{',' if i % 3 == 0 else ''}\"q é.exr" for i in range(n)],
        "mse": x, "n": rng.integers(-5, 5, n), "ok": rng.random(n) < 0.5,
        "f32": x.astype(np.float32), "whole": np.round(x),
    }
    write_csv(tmp_path / "a.csv", cols)
    pd.DataFrame(cols).to_csv(tmp_path / "b.csv", index=False)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    back = pd.read_csv(tmp_path / "a.csv")
    if n:
        np.testing.assert_array_equal(back["mse"].to_numpy(), x)  # round trip, bit for bit


def test_unequal_columns_are_refused(tmp_path):
    with pytest.raises(ValueError, match="equal lengths"):
        write_csv(tmp_path / "a.csv", {"a": [1, 2], "b": [1]})
