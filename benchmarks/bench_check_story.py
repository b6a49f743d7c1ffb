"""A 16x16 region 30% too dark: does ``ese check`` say BIASED, name the family that rejected, and does its saved map
locate the region? (docs/ci.md, "What `ese check` tests".)

Per noise kind, 20 seeded sets of N = 32 renders of 64x64 pixels (mean 1), the region at a random place. "located":
the element of the reported map with the most negative t overlaps the region. Run:
``python benchmarks/bench_check_story.py`` (under a minute).
"""

from __future__ import annotations

import numpy as np

from ese_toolkit.gates import check


def _noise(kind: str, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    if kind == "gaussian":
        return rng.normal(1.0, 0.3, shape)
    if kind == "exponential":
        return rng.exponential(1.0, shape)
    return rng.lognormal(0.0, 1.2, shape) / np.exp(0.72)  # skewness ~ 9 per pixel


def main(trials: int = 20) -> None:
    print("| noise | biased | rejected by a tile level | by the whole image only | located by the saved map |")
    print("|---|---:|---:|---:|---:|")
    for kind in ("gaussian", "exponential", "lognormal"):
        rng = np.random.default_rng(5)
        biased = tiles = image_only = located = 0
        for _ in range(trials):
            x = _noise(kind, rng, (32, 64, 64))
            i, j = rng.integers(0, 48, 2)
            x[:, i : i + 16, j : j + 16] *= 0.7
            r = check(x, np.ones((64, 64)))
            biased += r.verdict == "biased"
            tiles += any(f != "whole image" for f in r.rejected_by)
            image_only += r.rejected_by == ("whole image",)
            k = r.tile
            t = r.t_map[:, :, 0]
            if np.isfinite(t).any():
                a, b = np.unravel_index(np.nanargmin(t), t.shape)
                located += (a * k < i + 16 and (a + 1) * k > i) and (b * k < j + 16 and (b + 1) * k > j)
        print(f"| {kind} | {biased}/{trials} | {tiles}/{trials} | {image_only}/{trials} | {located}/{trials} |")


if __name__ == "__main__":
    main()
