"""End-to-end speed and memory of ``ese analyze``, as a user runs it, in one script.

Run: ``python benchmarks/bench_analyze.py [--n 120] [--repeat 3] [--quick]``.

Writes ``2 n`` float32 RGB ZIP EXRs of 512 x 512 (a smooth reference plus
noise), a reference, and 32 renders of 1920 x 1080 into a temporary folder.
Every timed command is a fresh process, timed by this script from its start
to its exit (the wall time a user waits), the best of ``--repeat`` runs
(the spread is printed: the machine may be shared). Rows:

- ``decode``: reading every channel of the ``n`` files in one process, with
  OpenEXR, and with OpenImageIO on 1 and 2 threads (the I/O floor); with
  the toolkit's own reader (:mod:`ese_toolkit.io.exr_scanline`, the fast
  path); and OpenEXR in two processes at once, each with half the files
  (what two workers could at best do on this machine at that moment);
- ``api fresh``: ``ese.analyze(files, reference)`` (default workers);
  ``api warm``: a second call in that process; ``workers=1`` / ``2`` warm;
- ``cli``: ``ese analyze FOLDER --out OUT --quiet``, defaults (figures,
  report, cache), with ``--no-plots``, and the rerun with every chunk cached;
- ``figures``: ``save_analysis_plots`` of the default set, in-process;
- ``baseline``: ``benchmarks/baseline_script.py``, the plain one-process
  numpy script a user would write;
- ``authors``: ``benchmarks/authors_pipeline.py`` (the published pipeline's
  work per file) against ``ese.analyze`` with the same settings
  (no reference, paper convention), fresh process;
- ``1920x1080``: N=32, api fresh against decode;
- ``commands``: at 1920x1080, N=32 (``--commands``; with ``--uhd`` also
  3840x2160, N=8): ``ese check FOLDER``, ``ese compare SAVED FOLDER``,
  ``ese convergence SAVED FOLDER`` and ``ese analyze --out``, each a fresh
  process, against one-process OpenEXR decoding of the same files;
- ``peak MB``: the largest summed proportional set size (PSS, so pages that
  forked workers share are counted once) of the process tree of
  ``ese.analyze`` at N = n and 2 n.

Targets (issue 12, 2 cores): api fresh <= 1.0 decode; cli <= 1.5 decode;
authors >= 10 api (same settings); api fresh <= 0.6 baseline; workers 1 -> 2
>= 1.8x; peak(2n) / peak(n) <= 1.25.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["main", "write_set"]

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

_API = r"""
import json, sys, time
args = json.loads(sys.argv[1])
import ese_toolkit as ese
kw = dict(examples=False, **args["kw"])
t0 = time.perf_counter()
r = ese.analyze(args["files"], args["ref"], **kw)
t1 = time.perf_counter()
out = {"first": t1 - t0, "n": r.n, "emse": r.expected_mse.value}
for w in args.get("again", []):
    t = time.perf_counter()
    ese.analyze(args["files"], args["ref"], **{**kw, "workers": w})
    out[f"warm_{w}"] = time.perf_counter() - t
if args.get("figures"):
    from ese_toolkit.plots import save_analysis_plots
    t = time.perf_counter()
    r2 = ese.analyze(args["files"], args["ref"], **{**kw, "examples": True})
    t = time.perf_counter()
    save_analysis_plots(r2, args["figures"])
    out["figures"] = time.perf_counter() - t
print(json.dumps(out))
"""

_DECODE = r"""
import json, sys, time
files = json.loads(sys.argv[1]); how = sys.argv[2]
t0 = time.perf_counter()
if how == "ese":
    from ese_toolkit.io import read_image
    for p in files:
        read_image(p)
elif how == "openexr":
    import OpenEXR
    for p in files:
        with OpenEXR.File(p, separate_channels=True) as f:
            for part in f.parts:
                for ch in part.channels.values():
                    _ = ch.pixels
else:
    import OpenImageIO as oiio
    oiio.attribute("threads", int(how[-1]))
    oiio.attribute("exr_threads", int(how[-1]))
    for p in files:
        inp = oiio.ImageInput.open(p)
        inp.read_image(0, 0, 0, inp.spec().nchannels, "float")
        inp.close()
print(json.dumps({"inner": time.perf_counter() - t0}))
"""


def write_set(folder: Path, n: int, width: int, height: int, *, seed: int = 0, prefix: str = "render") -> tuple[list[Path], Path]:
    """``n`` renders in ``folder`` and ``<folder>-reference.exr`` (float32 RGB, ZIP); kept when already there."""
    import numpy as np

    done = folder / f".complete-{n}-{width}x{height}"
    if done.is_file():
        return sorted(folder.glob(f"{prefix}_*.exr"))[:n], folder.parent / f"{folder.name}-reference.exr"

    from ese_toolkit.io import write_exr

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width] / max(width, height)
    base = 0.3 + 0.2 * np.sin(6 * x) * np.cos(4 * y)
    ref = np.stack([base, 0.8 * base, 0.6 * base + 0.1 * x], axis=-1).astype(np.float32)
    write_exr(folder.parent / f"{folder.name}-reference.exr", ref)
    paths = []
    for i in range(n):
        p = folder / f"{prefix}_{i:04d}.exr"
        noise = rng.gamma(0.5, 0.1, ref.shape).astype(np.float32) - np.float32(0.05)  # skewed noise
        write_exr(p, ref + noise)
        paths.append(p)
    done.touch()
    return paths, folder.parent / f"{folder.name}-reference.exr"


class _TreeSampler:
    """Peak summed PSS (else RSS) of a process and its descendants, sampled every 20 ms."""

    def __init__(self, pid: int) -> None:
        import psutil

        self.root = psutil.Process(pid)
        self.peak = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import psutil

        while not self.stop.is_set():
            total = 0
            try:
                procs = [self.root, *self.root.children(recursive=True)]
            except psutil.Error:
                break
            for p in procs:
                try:
                    m = p.memory_full_info()
                    total += getattr(m, "pss", m.rss)
                except psutil.Error:
                    pass
            self.peak = max(self.peak, total)
            self.stop.wait(0.02)

    def done(self) -> float:
        self.stop.set()
        self.thread.join()
        return self.peak / 2**20


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _cpu_children() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd: list[str], *, memory: bool = False, ok: tuple[int, ...] = (0,)) -> tuple[float, dict, float | None]:
    """(wall seconds from start to exit, the JSON it printed last or {}, peak MB or None).

    The JSON gets ``"cpu"``: the CPU seconds of the whole process tree (its
    workers are waited for, so their time is included).
    """
    c0 = _cpu_children()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    sampler = _TreeSampler(proc.pid) if memory else None
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    cpu = _cpu_children() - c0
    peak = sampler.done() if sampler else None
    if proc.returncode not in ok:
        raise RuntimeError(f"{' '.join(cmd[:3])} failed ({proc.returncode}):\n{err[-2000:]}")
    lines = [ln for ln in out.strip().splitlines() if ln.startswith("{")]
    return wall, {**(json.loads(lines[-1]) if lines else {}), "cpu": cpu}, peak


def _timed_pair(cmds: list[list[str]]) -> tuple[float, dict, None]:
    """Like :func:`_timed` for commands started together: wall seconds until the last exits."""
    c0 = _cpu_children()
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()) for c in cmds]
    for proc in procs:
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"decode failed ({proc.returncode}):\n{err[-2000:]}")
    return time.perf_counter() - t0, {"cpu": _cpu_children() - c0}, None


def _best(fn, repeat: int) -> tuple[float, float, dict]:
    """(best wall, worst wall, the output of the best run) over ``repeat`` runs."""
    runs = [fn() for _ in range(repeat)]
    runs.sort(key=lambda r: r[0])
    return runs[0][0], runs[-1][0], runs[0][1]


def _api(files, ref, kw=None, again=(), figures=None):
    args = {"files": [str(p) for p in files], "ref": None if ref is None else str(ref), "kw": kw or {}, "again": list(again), "figures": figures}
    return [sys.executable, "-c", _API, json.dumps(args)]


_HEAD = f"{'what':<58} {'seconds':>8} {'spread':>13} {'/ decode':>9} {'CPU s':>7} {'CPU/dec':>8}"


def _row(what: str, best: float, worst: float, ratio: float, cpu: float | None = None, cpu_dec: float | None = None) -> None:
    c = f" {cpu:>7.2f} {cpu / cpu_dec:>8.2f}" if cpu is not None and cpu_dec else ""
    print(f"{what:<58} {best:>8.2f} {f'{best:.2f}-{worst:.2f}':>13} {ratio:>9.2f}{c}", flush=True)


def _table(rows: list[tuple]) -> None:
    print(_HEAD)
    for r in rows:
        _row(*r)


def _load() -> str:
    try:
        return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=120, help="Renders of 512 x 512 (the memory row also uses 2 n).")
    ap.add_argument("--repeat", type=int, default=3, help="Runs per timed row (the best is reported).")
    ap.add_argument("--quick", action="store_true", help="Skip the 1920x1080, authors and memory rows.")
    ap.add_argument("--data", type=Path, default=None, help="Keep the generated renders in this folder and reuse them next time.")
    ap.add_argument("--commands", action="store_true", help="Only the rows of check, compare, convergence and analyze at 1920x1080, N=32.")
    ap.add_argument("--uhd", action="store_true", help="With --commands: also 3840x2160 at N=8.")
    args = ap.parse_args(argv)
    from ese_toolkit.parallel import START_METHOD, default_workers

    print(f"# {platform.platform()}, python {platform.python_version()}, {os.cpu_count()} CPUs ({default_workers()} usable), start method {START_METHOD}")
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {_load()} at start")
    # An installed package has its bytecode; this machine sets PYTHONDONTWRITEBYTECODE,
    # which would make every fresh process compile the toolkit again.
    import compileall

    compileall.compile_dir(str(ROOT / "ese_toolkit"), quiet=1)
    print(f"# ese_toolkit bytecode compiled first (PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', 'unset')})")
    tmp = args.data or Path(tempfile.mkdtemp(prefix="ese-bench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        if args.commands:
            _commands(tmp, args.repeat, 1920, 1080, 32)
            if args.uhd:
                _commands(tmp, args.repeat, 3840, 2160, 8)
        else:
            _run(tmp, args)
    finally:
        if args.data is None:
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"# {_load()} at the end")


def _run(tmp: Path, args: argparse.Namespace) -> None:
    n, rep = args.n, args.repeat
    t0 = time.perf_counter()
    paths, ref = write_set(tmp / "renders", 2 * n, 512, 512)
    files = paths[:n]
    folder = tmp / "set"  # the first n renders as a folder, for the CLI
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    for p in files:
        os.link(p, folder / p.name)
    print(f"# wrote {2 * n} 512x512 RGB float ZIP EXRs ({sum(p.stat().st_size for p in paths) / 2**20:.0f} MB) in {time.perf_counter() - t0:.1f} s")
    flist = json.dumps([str(p) for p in files])
    print()
    print(_HEAD)
    dec = {how: _best(lambda h=how: _timed([sys.executable, "-c", _DECODE, flist, h]), rep) for how in ("openexr", "oiio1", "oiio2", "ese")}
    halves = [json.dumps([str(p) for p in files[k::2]]) for k in (0, 1)]
    dec["pair"] = _best(lambda: _timed_pair([[sys.executable, "-c", _DECODE, h, "openexr"] for h in halves]), rep)
    d = dec["openexr"][0]
    cd = dec["openexr"][2]["cpu"]
    _row(f"decode only, one process, OpenEXR (N={n})", dec["openexr"][0], dec["openexr"][1], 1.0, cd, cd)
    _row("decode only, OpenImageIO, 1 thread", dec["oiio1"][0], dec["oiio1"][1], dec["oiio1"][0] / d, dec["oiio1"][2]["cpu"], cd)
    _row("decode only, OpenImageIO, 2 threads", dec["oiio2"][0], dec["oiio2"][1], dec["oiio2"][0] / d, dec["oiio2"][2]["cpu"], cd)
    _row("decode only, one process, ese read_image (fast path)", dec["ese"][0], dec["ese"][1], dec["ese"][0] / d, dec["ese"][2]["cpu"], cd)
    _row("decode only, OpenEXR, 2 processes at once (the floor)", dec["pair"][0], dec["pair"][1], dec["pair"][0] / d, dec["pair"][2]["cpu"], cd)
    fresh = _best(lambda: _timed(_api(files, ref, again=(None, 1, 2))), rep)
    warm = {k: fresh[2][k] for k in ("warm_None", "warm_1", "warm_2")}
    fresh_only = _best(lambda: _timed(_api(files, ref)), rep)
    _row("ese.analyze, fresh process (start to exit)", fresh_only[0], fresh_only[1], fresh_only[0] / d, fresh_only[2]["cpu"], cd)
    _row("  the same, second call in that process (pool warm)", warm["warm_None"], warm["warm_None"], warm["warm_None"] / d)
    _row("  workers=1, warm", warm["warm_1"], warm["warm_1"], warm["warm_1"] / d)
    _row("  workers=2, warm", warm["warm_2"], warm["warm_2"], warm["warm_2"] / d)
    ese = [sys.executable, "-m", "ese_toolkit.cli"]

    def cli(extra, fresh_out=True):
        out = tmp / "out"
        if fresh_out:
            shutil.rmtree(out, ignore_errors=True)
        return _timed([*ese, "analyze", str(folder), "-r", str(ref), "--out", str(out), "--quiet", *extra])

    c_full = _best(lambda: cli([]), rep)
    _row("ese analyze --out (defaults: figures, report, cache)", c_full[0], c_full[1], c_full[0] / d, c_full[2]["cpu"], cd)
    c_cached = _best(lambda: cli([], fresh_out=False), rep)  # the last full run left a complete cache
    _row("ese analyze --out, rerun, every chunk cached", c_cached[0], c_cached[1], c_cached[0] / d, c_cached[2]["cpu"], cd)
    c_noplots = _best(lambda: cli(["--no-plots"]), rep)
    _row("ese analyze --out --no-plots", c_noplots[0], c_noplots[1], c_noplots[0] / d, c_noplots[2]["cpu"], cd)
    base = _best(lambda: _timed([sys.executable, str(HERE / "baseline_script.py"), str(ref), *map(str, files)]), rep)
    _row("baseline_script.py (one-process numpy)", base[0], base[1], base[0] / d, base[2]["cpu"], cd)
    figs = _best(lambda: _timed(_api(files[:24], ref, figures=str(tmp / "figs"))), rep)[2]["figures"]
    print(f"\nfigures (save_analysis_plots, default set, in-process): {figs:.2f} s (target <= 0.4)", flush=True)
    print(f"two processes decode {d / dec['pair'][0]:.2f}x as fast as one (the most any 2-worker run can gain on this machine now)")
    targets = [
        ("api fresh / decode <= 1.0", fresh_only[0] / d, fresh_only[0] / d <= 1.0),
        ("cli / decode <= 1.5", c_full[0] / d, c_full[0] / d <= 1.5),
        ("api fresh / baseline <= 0.6", fresh_only[0] / base[0], fresh_only[0] / base[0] <= 0.6),
        ("workers 1 -> 2 speed-up >= 1.8", warm["warm_1"] / warm["warm_2"], warm["warm_1"] / warm["warm_2"] >= 1.8),
    ]
    if not args.quick:
        targets += _heavy(tmp, paths, ref, n, rep, d, cd)
    print()
    for what, value, ok in targets:
        print(f"{'met    ' if ok else 'NOT met'}  {what:<44} {value:.2f}")


def _heavy(tmp: Path, paths: list[Path], ref: Path, n: int, rep: int, d: float, cd: float) -> list[tuple[str, float, bool]]:
    """The authors' pipeline, 1920x1080 and memory rows; returns their targets."""
    files = paths[:n]
    authors = _best(lambda: _timed([sys.executable, str(HERE / "authors_pipeline.py"), *map(str, files)]), max(1, rep - 1))
    same = _best(lambda: _timed(_api(files, None, kw={"convention": "paper"})), rep)
    print("# the authors' pipeline and 1920x1080 ...", flush=True)
    big, big_ref = write_set(tmp / "hd", 32, 1920, 1080, seed=1)
    hd_dec = _best(lambda: _timed([sys.executable, "-c", _DECODE, json.dumps([str(p) for p in big]), "openexr"]), rep)
    hd_api = _best(lambda: _timed(_api(big, big_ref)), rep)
    print()
    _table([
        (f"authors' pipeline (N={n}, no reference, paper convention)", authors[0], authors[1], authors[0] / d, authors[2]["cpu"], cd),
        ("ese.analyze, the same settings, fresh process", same[0], same[1], same[0] / d, same[2]["cpu"], cd),
    ])
    mem = {}
    for m in (n, 2 * n):
        mem[m] = min(_timed(_api(paths[:m], ref), memory=True)[2] for _ in range(max(1, rep - 1)))
    print()
    print(f"{'1920x1080, N=32':<58} {'seconds':>8} {'spread':>13} {'/ decode':>9} {'CPU s':>7} {'CPU/dec':>8}")
    _row("  decode only, OpenEXR", hd_dec[0], hd_dec[1], 1.0, hd_dec[2]["cpu"], hd_dec[2]["cpu"])
    _row("  ese.analyze, fresh process", hd_api[0], hd_api[1], hd_api[0] / hd_dec[0], hd_api[2]["cpu"], hd_dec[2]["cpu"])
    print()
    for m, mb in mem.items():
        print(f"peak PSS of the process tree, ese.analyze N={m}: {mb:.0f} MB")
    return [
        ("authors / ese.analyze (same settings) >= 10", authors[0] / same[0], authors[0] / same[0] >= 10),
        (f"peak memory N={2 * n} / N={n} <= 1.25", mem[2 * n] / mem[n], mem[2 * n] / mem[n] <= 1.25),
    ]


def _commands(tmp: Path, rep: int, width: int, height: int, n: int) -> None:
    """The commands at one resolution, fresh processes, against one-process decoding of the N renders (issue 18)."""
    from ese_toolkit.io import write_sidecar

    t0 = time.perf_counter()
    tag = f"{width}x{height}"
    cand, ref = write_set(tmp / f"cand-{tag}", n, width, height, seed=1)
    base, _ = write_set(tmp / f"base-{tag}", n, width, height, seed=2)
    shutil.copyfile(ref, tmp / f"base-{tag}-reference.exr")
    for p in base:  # the baseline at half the budget: convergence needs two budgets
        write_sidecar(p, spp=1)
    for p in cand:
        write_sidecar(p, spp=2)
    ese = [sys.executable, "-m", "ese_toolkit.cli"]
    saved = tmp / f"saved-{tag}"
    if not (saved / "summary.json").is_file():
        subprocess.run([*ese, "analyze", str(base[0].parent), "-r", str(ref), "--out", str(saved), "--quiet", "--no-plots"], check=True,
                       env=_env(), stdout=subprocess.DEVNULL)
    print(f"# {tag}: {n} renders per set and a saved baseline analysis ready in {time.perf_counter() - t0:.1f} s; {_load()}", flush=True)
    folder, out = str(cand[0].parent), tmp / f"out-{tag}"

    def run(*args: str) -> tuple[float, float, dict]:
        def once():
            shutil.rmtree(out, ignore_errors=True)
            return _timed([*ese, *args], ok=(0, 1, 3))  # a gate's verdict is its exit code
        return _best(once, rep)

    dec = _best(lambda: _timed([sys.executable, "-c", _DECODE, json.dumps([str(p) for p in cand]), "openexr"]), rep)
    rows = [
        ("ese check FOLDER -r REF", run("check", folder, "-r", str(ref), "--out", str(out), "--quiet")),
        ("ese compare SAVED FOLDER -r REF", run("compare", str(saved), folder, "-r", str(ref), "--quiet")),
        ("ese convergence SAVED FOLDER -r REF --no-plots", run("convergence", str(saved), folder, "-r", str(ref), "--budget", "spp", "--out", str(out),
                                                            "--no-plots", "--quiet")),
        ("ese analyze FOLDER -r REF --out (defaults)", run("analyze", folder, "-r", str(ref), "--out", str(out), "--quiet")),
    ]
    print()
    print(f"{f'{tag}, N={n}':<58} {'seconds':>8} {'spread':>13} {'/ decode':>9} {'CPU s':>7} {'CPU/dec':>8}")
    _row("  decode only, OpenEXR, one process", dec[0], dec[1], 1.0, dec[2]["cpu"], dec[2]["cpu"])
    for what, (best, worst, info) in rows:
        _row(f"  {what}", best, worst, best / dec[0], info["cpu"], dec[2]["cpu"])
    print(f"# {_load()} after the {tag} rows", flush=True)


if __name__ == "__main__":
    main()
