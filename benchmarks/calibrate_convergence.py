"""Calibration of ``ese convergence`` over seeded repetitions on the toy integrator (exact references).

For each repetition it renders 4 sets (spp 1, 4, 16, 64) of ``--renders``
independent renders of the toy ``pt``, ``is`` and ``mcmc`` at ``--size`` x
``--size``, fits the rate and records

- how often beta's interval covers 1 (the true rate of ``pt`` and ``is``;
  for ``mcmc`` the figure shows how it actually converges), for both
  bootstrap methods, from the same renders;
- how often each proxy measured/predicted interval covers 1;
- the self-convergence ``b^2`` interval on one folder of ``--renders``
  renders at ``--self-spp`` spp, for ``pt`` (true ``b^2 = 0``: how often it
  includes 0) and ``pt-clamp`` (biased: how often it excludes 0).

Run::

    nice -n 10 python benchmarks/calibrate_convergence.py --reps 100

It prints markdown tables (for docs/convergence.md) and writes the raw
figures as JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ese_toolkit.rates import SelfConvergenceAccumulator, convergence  # noqa: E402
from ese_toolkit.color import to_scalar  # noqa: E402
from ese_toolkit.render.toy import reference, render  # noqa: E402

BUDGETS = (1, 4, 16, 64)


def _seed(rep: int, spp: int, k: int, salt: int = 0) -> int:
    return ((salt * 1_000 + rep) * 1_000 + spp) * 10_000 + k


def _sets(alg: str, rep: int, size: int, n: int) -> list[list[np.ndarray]]:
    return [[render(alg, width=size, height=size, spp=s, seed=_seed(rep, s, k)) for k in range(n)] for s in BUDGETS]


def _rates(alg: str, rep: int, size: int, n: int, ref: np.ndarray, n_boot: int) -> dict:
    sets = _sets(alg, rep, size, n)
    out = {}
    for method in ("bootstrap-t", "percentile"):
        c = convergence(sets, reference=ref, budgets=list(BUDGETS), method=method, n_boot=n_boot, seed=rep, self_check=False)
        out[method] = {
            "beta": c.beta.value,
            "low": c.beta.low,
            "high": c.beta.high,
            "p": c.p_rate_one,
            "ratios": [[s.ratio_low, s.ratio_high] for s in c.sets[1:]],
            "bands": {b.band: [b.beta, b.low, b.high] for b in c.bands},
        }
    return out


def _bias2(alg: str, rep: int, size: int, n: int, spp: int, ref: np.ndarray) -> list[float]:
    acc = SelfConvergenceAccumulator(to_scalar(ref))
    for k in range(n):
        acc.add(to_scalar(render(alg, width=size, height=size, spp=spp, seed=_seed(rep, spp, k, salt=7))))
    b = acc.result().bias2
    return [b.value, b.low, b.high]


def _cover(lo: float, hi: float, x: float) -> bool:
    return bool(lo <= x <= hi)


def _tables(raw: dict, args: argparse.Namespace) -> str:
    lines = [
        f"{args.reps} repetitions; toy {args.size} x {args.size}; spp {', '.join(map(str, BUDGETS))}; {args.renders} renders per set; B = {args.boot}; 95% intervals.",
        "",
        "| algorithm | method | mean beta | sd beta | beta interval covers 1 | mean interval width | every proxy ratio interval covers 1 | proxy ratio intervals covering 1 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for alg, reps in raw["rates"].items():
        for method in ("bootstrap-t", "percentile"):
            r = [x[method] for x in reps]
            beta = np.array([x["beta"] for x in r])
            cov = np.mean([_cover(x["low"], x["high"], 1.0) for x in r])
            width = np.mean([x["high"] - x["low"] for x in r])
            allr = np.mean([all(_cover(lo, hi, 1.0) for lo, hi in x["ratios"]) for x in r])
            each = np.mean([_cover(lo, hi, 1.0) for x in r for lo, hi in x["ratios"]])
            lines.append(f"| {alg} | {method} | {beta.mean():.4f} | {beta.std(ddof=1):.4f} | {cov:.0%} | {width:.3f} | {allr:.0%} | {each:.1%} |")
    lines += ["", "Per band (bootstrap-t): mean beta, and how often its interval covers 1.", "", "| algorithm | low | mid | high |", "|---|---|---|---|"]
    for alg, reps in raw["rates"].items():
        cells = []
        for band in ("low", "mid", "high"):
            v = np.array([x["bootstrap-t"]["bands"][band] for x in reps])
            cells.append(f"{v[:, 0].mean():.3f} (covers 1: {np.mean((v[:, 1] <= 1) & (v[:, 2] >= 1)):.0%})")
        lines.append(f"| {alg} | " + " | ".join(cells) + " |")
    lines += ["", f"Self-convergence, one folder of {args.renders} renders at {args.self_spp} spp:", "", "| algorithm | mean b^2 | b^2 interval includes 0 | excludes 0 |", "|---|---|---|---|"]
    for alg, v in raw["bias2"].items():
        v = np.array(v)
        inc = np.mean((v[:, 1] <= 0) & (v[:, 2] >= 0))
        lines.append(f"| {alg} | {v[:, 0].mean():.3g} | {inc:.0%} | {1 - inc:.0%} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=100)
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--renders", type=int, default=64)
    ap.add_argument("--boot", type=int, default=2000)
    ap.add_argument("--self-spp", type=int, default=4)
    ap.add_argument("--algorithms", default="pt,is,mcmc")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    ref = reference(args.size, args.size)
    t0 = time.time()
    raw: dict = {"rates": {a: [] for a in args.algorithms.split(",")}, "bias2": {"pt": [], "pt-clamp": []}}
    for rep in range(args.reps):
        for alg in raw["rates"]:
            raw["rates"][alg].append(_rates(alg, rep, args.size, args.renders, ref, args.boot))
        for alg in raw["bias2"]:
            raw["bias2"][alg].append(_bias2(alg, rep, args.size, args.renders, args.self_spp, ref))
        if (rep + 1) % 10 == 0:
            print(f"  {rep + 1}/{args.reps} repetitions, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    raw["machine"] = f"{platform.machine()}, {platform.processor() or platform.system()}, Python {platform.python_version()}"
    raw["date"] = dt.datetime.now(dt.timezone.utc).isoformat(timespec="minutes")
    raw["seconds"] = time.time() - t0
    print(_tables(raw, args))
    print(f"\n{raw['machine']}; {raw['date']}; {raw['seconds']:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(raw) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
