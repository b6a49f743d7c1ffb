"""Calibration of the bias gate ``check``: false alarms on unbiased sets and power on biased ones.

One run prints (and appends to ``--out`` as it goes) two markdown tables:
the share of "biased", "inconclusive" and "unbiased" verdicts on unbiased
sets (pixel estimators with exact references, the toy integrators, Mitsuba 3
at 1 and 4 spp against a 4096-spp reference, LuxCore at 4 spp) and on biased
ones (3% on firefly pixels, a 3x3 region wrong by 20%, Mitsuba max_depth 4,
the toy ``pt-clamp``, LuxCore clamped), and the committed Cornell-box
fixtures. Seeded: a rerun gives the same table.

    nice -n 10 python benchmarks/calibrate_gates.py --out calibration.md
    python benchmarks/calibrate_gates.py --quick

Mitsuba sets are rendered once into ``--cache`` (default
``/work/data/mitsuba_calib``; see :func:`render_mitsuba_cache`) and reused.
The compare gate's rows live in a separate section (``COMPARE_SECTIONS``),
added by its owner through :func:`register`.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _calibration_data as data  # noqa: E402

from ese_toolkit.gates import check  # noqa: E402

__all__ = ["Row", "check_rows", "run_row", "register", "render_mitsuba_cache", "sequential_calibration", "main"]

ROOT = Path(__file__).resolve().parents[1]
#: Extra sections (title, rows function) run after check's, e.g. compare's.
COMPARE_SECTIONS: list[tuple[str, Callable[[bool], list]]] = []


def register(title: str, rows: Callable[[bool], list]) -> None:
    """Add a section (``rows(quick) -> list of Row``) to the run."""
    COMPARE_SECTIONS.append((title, rows))


@dataclass
class Row:
    """One table row: ``sets()`` yields argument tuples for ``run`` (default :func:`check`: ``(renders, reference)``).

    ``expect`` is "null" or "power"; ``run(*args, alpha=...)`` must return an
    object with a ``verdict`` (compare's rows pass their own ``run``).
    """

    name: str
    n: int
    expect: str
    sets: Callable[[], Iterator[tuple]]
    note: str = ""
    run: Callable | None = None


def _pixel_rows(kind: str, ns, count: int, *, scale: float = 1.0, label: str | None = None) -> list[Row]:
    rows = []
    for n in ns:
        def gen(n=n, seed=zlib.crc32(f"{kind} {n} {scale}".encode())):
            rng = np.random.default_rng(seed)
            for _ in range(count):
                yield data.pixel_set(kind, n, rng, scale=scale)

        rows.append(Row(label or kind, n, "null" if scale == 1.0 else "power", gen))
    return rows


def _files_row(name: str, folder: str, n: int, count: int, expect: str, cache: Path) -> Row:
    got = data.mitsuba_sets(folder, n, cache=cache)

    def gen():
        if got is None:
            return
        sets, ref = got
        for s in sets[:count]:
            yield s, ref

    note = "" if got is not None else f"not rendered: {cache / folder} missing"
    return Row(name, n, expect, gen, note)


def _toy_row(alg: str, n: int, count: int, expect: str) -> Row:
    def gen():
        rng = np.random.default_rng(zlib.crc32(f"{alg} {n}".encode()))
        for _ in range(count):
            yield data.toy_set(alg, n, rng)

    return Row(f"toy {alg} (16 spp)", n, expect, gen)


def _luxcore_rows() -> list[Row]:
    lux = data.luxcore_sets()
    rows = []
    for key, expect in (("unbiased", "null"), ("clamped", "power")):
        folders = lux[key]

        def gen(folders=folders):
            for f in folders:
                yield f, f / "reference.exr"

        note = "" if folders else f"absent: no {key} sets in {data.LUXCORE}"
        rows.append(Row(f"LuxCore 4 spp {key}" + (" (maxvalue 1 and 10)" if key == "clamped" else ""), 30, expect, gen, note))
    return rows


def check_rows(quick: bool = False, *, cache: Path = data.MITSUBA_CACHE) -> list[Row]:
    """The rows of check's tables (``quick``: a few sets per row)."""
    big, mid, small = (10, 6, 4) if quick else (150, 60, 20)
    rows: list[Row] = []
    for kind in ("exponential", "poisson", "zero_inflated", "fireflies"):
        rows += _pixel_rows(kind, (16, 32), big)
        rows += _pixel_rows(kind, (64,), mid)
    rows += _pixel_rows("gaussian", (16, 32), mid)
    rows += [_toy_row("pt", 32, small, "null"), _toy_row("is", 32, small, "null")]
    rows += [_files_row("Mitsuba cbox 1 spp", "path_spp1", n, big, "null", cache) for n in (16, 32)]
    rows += [_files_row("Mitsuba cbox 4 spp", "path_spp4", n, mid, "null", cache) for n in (16, 32)]
    rows += [r for r in _luxcore_rows() if r.expect == "null"]
    # power
    rows += _pixel_rows("fireflies", (32,), small, scale=1.03, label="fireflies x 1.03")

    def region(count=small):
        rng = np.random.default_rng(99)
        for _ in range(count):
            yield data.region_set(32, rng)

    rows.append(Row("3x3 region 4.0 vs 5.0 (64x64 Poisson)", 32, "power", region))
    rows.append(_files_row("Mitsuba cbox max_depth 4, 1 spp", "depth4_spp1", 32, small, "power", cache))
    rows.append(_toy_row("pt-clamp", 32, small, "power"))
    rows += [r for r in _luxcore_rows() if r.expect == "power"]
    return rows


def run_row(row: Row, *, alpha: float) -> dict:
    """Run ``row.run`` (default :func:`check`) on every set of ``row``; count the verdicts."""
    run = row.run or check
    t0 = time.perf_counter()
    counts: Counter = Counter()
    for args in row.sets():
        counts[run(*args, alpha=alpha).verdict] += 1
    return {"row": row, "counts": counts, "sets": sum(counts.values()), "seconds": time.perf_counter() - t0}


def _line(res: dict) -> str:
    row, c, n = res["row"], res["counts"], res["sets"]
    if not n:
        return f"| {row.name} | {row.n} | 0 | - | - | - | {row.note or 'no sets'} |"
    f = lambda k: f"{c[k]}/{n} ({c[k] / n:.1%})"  # noqa: E731
    return f"| {row.name} | {row.n} | {n} | {f('biased')} | {f('inconclusive')} | {f('unbiased')} | {res['seconds']:.1f} s |"


_HEAD = "| set | N | sets | biased | inconclusive | unbiased | time |\n|---|---|---|---|---|---|---|"


def _fixtures(alpha: float, emit) -> None:
    emit("\n### Committed Cornell-box fixtures (`check DIR`)\n\n| fixture | verdict | tile | global p |\n|---|---|---|---|")
    for name in ("cbox_path", "cbox_ptracer", "cbox_path_spp8"):
        r = check(ROOT / "fixtures" / name, alpha=alpha)
        emit(f"| `fixtures/{name}` | {r.verdict} | {r.tile} | {r.p_value:.3g} |")


def render_mitsuba_cache(cache: Path) -> None:
    """Render the Mitsuba sets the rows read (32x32 Cornell box, 4096-spp reference), if absent."""
    from ese_toolkit.render.mitsuba import render_mitsuba

    ref = cache / "path_spp1" / "reference.exr"
    jobs = [
        ("path_spp1", dict(runs=4800, spp=1, reference_spp=4096, seed=0)),
        ("depth4_spp1", dict(runs=640, spp=1, max_depth=4, reference=ref, seed=100000)),
        ("path_spp4", dict(runs=1600, spp=4, reference=ref, seed=200000)),
    ]
    for name, kw in jobs:
        if not (cache / name / "reference.exr").is_file():
            render_mitsuba(cache / name, width=32, height=32, workers=1, progress=False, overwrite=True, **kw)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a few sets per row (smoke run)")
    ap.add_argument("--alpha", type=float, default=0.01)
    ap.add_argument("--cache", type=Path, default=data.MITSUBA_CACHE, help="folder of the cached Mitsuba sets")
    ap.add_argument("--render", action="store_true", help="render missing Mitsuba sets into --cache first")
    ap.add_argument("--out", type=Path, default=None, help="append the tables to this file as they come")
    ap.add_argument("--sequential", action="store_true", help="run only the sequential looks' table (calibrate_sequential.py)")
    a = ap.parse_args(argv)
    if a.sequential:
        return sequential_calibration(a.quick, alpha=a.alpha, out=a.out)
    emit = data.emitter(a.out)

    if a.render:
        render_mitsuba_cache(a.cache)
    t0 = time.perf_counter()
    emit(f"## check calibration, alpha = {a.alpha:g} ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.processor() or platform.machine()}, {'quick' if a.quick else 'full'})")
    rows = check_rows(a.quick, cache=a.cache)
    for expect, title in (("null", "Unbiased sets (false alarms = biased)"), ("power", "Biased sets (power = biased)")):
        emit(f"\n### {title}\n\n{_HEAD}")
        for row in rows:
            if row.expect == expect:
                emit(_line(run_row(row, alpha=a.alpha)))
    _fixtures(a.alpha, emit)
    for title, fn in COMPARE_SECTIONS:
        emit(f"\n### {title}\n\n{_HEAD}")
        for row in fn(a.quick):
            emit(_line(run_row(row, alpha=a.alpha)))
    emit(f"\nelapsed: {time.perf_counter() - t0:.0f} s")


def sequential_calibration(quick: bool = False, *, alpha: float = 0.01, out: Path | None = None) -> None:
    """The sequential looks' table: 200 loops of up to 5 looks on unbiased sets (``benchmarks/calibrate_sequential.py``)."""
    import calibrate_sequential

    calibrate_sequential.main([*(["--quick"] if quick else []), "--alpha", str(alpha), *(["--out", str(out)] if out else [])])


if __name__ == "__main__":
    main()
