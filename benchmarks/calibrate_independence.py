"""False-warning rate and power of the independence check (ese_toolkit.independence).

Calibration: 200 seeded sets of N independent renders for each noise source
(toy ``pt`` and ``is`` from ``ese_toolkit.render.toy``, and synthetic skewed,
zero-inflated noise with fireflies); each set against the exact (or a
deliberately biased) reference. D_ab over consecutive pairs and the error
variance sum are computed here with numpy, as the analysis streams them.

Power: sets where some renders repeat the seed of the render before them,
either bit for bit (caught by the digests) or as near copies (1e-6 relative
rounding differences: only the pair correlation can catch them), and sets where
every render repeats one seed.

Run: ``python benchmarks/calibrate_independence.py [--sets 200] [--n 30] [--size 32]``
"""

from __future__ import annotations

import argparse
import datetime as dt
import platform

import numpy as np

from ese_toolkit.independence import RULE, independence, pixel_digest
from ese_toolkit.render.toy import reference, render

W = np.array([0.212671, 0.715160, 0.072169])


def _toy_set(alg: str, n: int, size: int, seed: int) -> list[np.ndarray]:
    return [render(alg, width=size, height=size, spp=4, seed=seed * 1000 + k).astype(np.float32) for k in range(n)]


def _skewed_set(n: int, size: int, seed: int) -> list[np.ndarray]:
    """Renderer-like noise: lognormal, 30 % zeros, rare fireflies (x 200), mean 1 per pixel."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = rng.lognormal(0.0, 1.0, (size, size, 3)) / np.exp(0.5)
        x *= rng.random((size, size, 1)) > 0.3
        x /= 0.7
        fire = rng.random((size, size, 1)) < 1e-3
        x = np.where(fire, x * 200.0, x)
        out.append(x.astype(np.float32))
    return out


def _stats(renders: list[np.ndarray], ref: np.ndarray):
    e = np.stack([r.astype(np.float64) @ W - ref for r in renders])  # luminance errors
    pairs = np.array([(i, i + 1) for i in range(len(renders) - 1)])
    d = np.array([float(np.sum((e[a] - e[b]) ** 2)) for a, b in pairs])
    v = float(e.var(axis=0, ddof=1).sum())
    return [pixel_digest(r) for r in renders], pairs, d, v


def _repeat(renders: list[np.ndarray], k: int, *, near: bool, rng: np.random.Generator) -> list[np.ndarray]:
    """Make ``k`` renders repeat the seed of their predecessor (near copies when ``near``)."""
    out = list(renders)
    for i in rng.choice(np.arange(1, len(out)), size=k, replace=False):
        src = out[i - 1]
        # near copy: rounding noise of 1e-6 relative, distinct per file (a re-render of the same seed
        # with another thread count or summation order), so no digest matches
        out[i] = (src * np.float32(1 + 1e-6 * i)).astype(np.float32) if near else src.copy()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=200)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--size", type=int, default=32)
    a = ap.parse_args()
    n, size = a.n, a.size
    ref_toy = (reference(size, size).astype(np.float64) @ W)
    sources = {
        "toy pt": lambda s: (_toy_set("pt", n, size, s), ref_toy),
        "toy is": lambda s: (_toy_set("is", n, size, s), ref_toy),
        "toy pt, biased reference (x 0.9)": lambda s: (_toy_set("pt", n, size, s), 0.9 * ref_toy),
        "skewed synthetic": lambda s: (_skewed_set(n, size, s), np.ones((size, size))),
        "Gaussian (control)": lambda s: (list(np.random.default_rng(s).normal(1.0, 0.5, (n, size, size, 3)).astype(np.float32)), np.ones((size, size))),
    }
    print(f"# independence check: N = {n} renders of {size}x{size}, rule {RULE}, {a.sets} seeded sets per row")
    print(f"# {platform.node()} {platform.machine()} python {platform.python_version()}, {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC")
    print("\n## False warnings on independent sets")
    print("| source | warnings | rate | mean rho | sd rho | max rho/se | 99th percentile rho/se |")
    print("|---|---|---|---|---|---|---|")
    for name, make in sources.items():
        warn, rhos, zs = 0, [], []
        for s in range(a.sets):
            rs, ref = make(s)
            res = independence(*_stats(rs, ref))
            warn += not res.independent
            rhos.append(res.rho)
            zs.append(res.rho / res.rho_se)
        print(f"| {name} | {warn}/{a.sets} | {warn / a.sets:.3f} | {np.mean(rhos):+.4f} | {np.std(rhos):.4f} "
              f"| {np.max(zs):+.2f} | {np.quantile(zs, 0.99):+.2f} |")
    print("\n## Power: renders that repeat the seed of the one before")
    print("| source | repeats (of N) | stored | detected | rate | mean rho |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(12345)
    for name in ("toy pt", "skewed synthetic", "Gaussian (control)"):
        for k in (1, 3, 6, 15):
            for near in (False, True):
                hit, rhos = 0, []
                for s in range(a.sets):
                    rs, ref = sources[name](10_000 + s)
                    res = independence(*_stats(_repeat(rs, k, near=near, rng=rng), ref))
                    hit += not res.independent
                    rhos.append(res.rho)
                print(f"| {name} | {k} | {'near copy (not bit-identical)' if near else 'bit-identical'} | {hit}/{a.sets} | {hit / a.sets:.3f} | {np.mean(rhos):+.3f} |")
    print("\n## Power: pairs of seeds (every second render repeats the one before, as a near copy)")
    print("| source | detected | rate | mean rho |")
    print("|---|---|---|---|")
    for name in ("toy pt", "skewed synthetic", "Gaussian (control)"):
        hit, rhos = 0, []
        for s in range(a.sets):
            rs, ref = sources[name](20_000 + s)
            rs = [r if k % 2 == 0 else (rs[k - 1] * np.float32(1 + 1e-6)).astype(np.float32) for k, r in enumerate(rs)]
            res = independence(*_stats(rs, ref))
            hit += not res.independent
            rhos.append(res.rho)
        print(f"| {name} | {hit}/{a.sets} | {hit / a.sets:.3f} | {np.mean(rhos):+.3f} |")
    rs, ref = sources["toy pt"](99)
    same = [rs[0].copy() for _ in rs]
    res = independence(*_stats(same, ref))
    print(f"\nAll {n} renders from one seed: independent={res.independent}, rho={res.rho}, message: {res.message}")


if __name__ == "__main__":
    main()
