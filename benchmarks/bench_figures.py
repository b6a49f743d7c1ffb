"""Seconds to write the default figure set of ``ese analyze`` (issue 12: at most 0.4 s), cold and warm.

Run: ``python benchmarks/bench_figures.py [--n 24] [--repeat 3] [--data DIR] [--source CHECKOUT]``
(``--source`` times another checkout's ``ese_toolkit``, e.g. main, for a before/after table).

Writes ``n`` float32 RGB ZIP EXRs of 512 x 512 and a reference (the set of
``bench_analyze.py``; ``--data`` keeps and reuses it), then, in fresh
processes, analyses them with ``ese.analyze(..., examples=True)`` and times
``save_analysis_plots`` of the default set (:data:`ANALYSIS_PLOTS`, PNG,
:data:`DEFAULT_DPI`) in that process, as ``bench_analyze.py`` does:

- ``cold``: the first call, matplotlib not yet imported (its import included);
- ``import``: ``import matplotlib.figure`` and the Agg backend alone, in a
  fresh process after the same analysis (the part of ``cold`` no figure code
  can remove);
- ``warm``: a second call in the same process (default workers), then with
  ``workers=1`` (all in the process) and ``workers=2`` (half in a forked
  child) where the version has the option;
- per kind, warm: building the figure (``make``: artists and the one layout
  measurement) and writing the PNG (``png``: drawing and encoding), best of
  ``--repeat``; the report (``write_report`` embedding the saved PNGs).

Wall seconds and the CPU seconds of the process are printed (with
``workers=2`` the forked child's CPU time is not in them) (the CPU time
moves much less on a shared machine). Each figure is the best of
``--repeat`` fresh processes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["main"]

HERE = Path(__file__).resolve().parent

_CHILD = r"""
import json, sys, time
args = json.loads(sys.argv[1])
import ese_toolkit as ese
a = ese.analyze(args["files"], args["ref"], examples=True)
assert "matplotlib" not in sys.modules
out = {}
def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    r = fn()
    return r, time.perf_counter() - w, time.process_time() - c
if args["what"] == "import":
    _, out["import"], out["import_cpu"] = timed(lambda: (__import__("matplotlib.figure"), __import__("matplotlib.backends.backend_agg")))
else:
    from ese_toolkit.plots import ANALYSIS_PLOTS, make_figure, save_analysis_plots
    try:
        from ese_toolkit.plots import figure_bytes
    except ImportError:  # a version before issue 12 (for a before/after table)
        import io
        def figure_bytes(fig, fmt):
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=150)
            return buf.getvalue()
    from ese_toolkit.report import write_report
    d = args["out"]
    kw = {} if args["workers"] is None else {"workers": args["workers"]}
    _, out["cold"], out["cold_cpu"] = timed(lambda: save_analysis_plots(a, d + "/cold", **kw))
    _, out["warm"], out["warm_cpu"] = timed(lambda: save_analysis_plots(a, d + "/warm", **kw))
    import inspect
    if "workers" in inspect.signature(save_analysis_plots).parameters:
        for w in (1, 2):
            _, out[f"warm_{w}"], _c = timed(lambda: save_analysis_plots(a, d + f"/warm{w}", workers=w))
    for k in ANALYSIS_PLOTS:
        best = [1e9, 1e9]
        for _ in range(args["repeat"]):
            fig, t_make, _c = timed(lambda: make_figure(k, [a]))
            _, t_png, _c = timed(lambda: figure_bytes(fig, "png"))
            best = [min(best[0], t_make), min(best[1], t_png)]
        out[k] = best
    _, out["report"], _c = timed(lambda: write_report([a], d + "/warm/report.html", assets=d + "/warm"))
out["source"] = ese.__file__
print(json.dumps(out))
"""


def _child(files: list[Path], ref: Path, what: str, out: Path, repeat: int, source: Path, workers: int | None = None) -> dict:
    arg = json.dumps({"files": [str(p) for p in files], "ref": str(ref), "what": what, "out": str(out), "repeat": repeat,
                      "workers": workers})
    env = {**os.environ, "PYTHONPATH": str(source) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", _CHILD, arg], capture_output=True, text=True, env=env, cwd=source, check=False)
    if res.returncode != 0:
        raise SystemExit(f"bench_figures: the timed process failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24, help="Renders of 512 x 512 in the analysis.")
    ap.add_argument("--repeat", type=int, default=3, help="Fresh processes per figure (the best is printed).")
    ap.add_argument("--data", type=Path, default=None, help="Keep the generated renders in this folder and reuse them.")
    ap.add_argument("--workers", type=int, default=None, help="workers= of the cold and warm calls (default: the library's).")
    ap.add_argument("--source", type=Path, default=HERE.parent, help="Time the ese_toolkit of this checkout (default: this one).")
    args = ap.parse_args(argv)
    source = args.source.resolve()
    sys.path.insert(0, str(HERE))
    from bench_analyze import write_set

    with tempfile.TemporaryDirectory(prefix="ese-bench-figures-") as tmp:
        root = args.data or Path(tmp)
        files, ref = write_set(root / "renders", args.n, 512, 512)
        print(f"# {platform.platform()}, python {platform.python_version()}, {os.cpu_count()} CPUs, "
              f"load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"# {len(files)} renders of 512x512, save_analysis_plots of the default set at the default dpi, "
              f"workers={args.workers or 'default'}, ese_toolkit of {source}")
        runs = [_child(files, ref, "figures", Path(tmp) / f"out{i}", args.repeat, source, args.workers) for i in range(args.repeat)]
        if not runs[0]["source"].startswith(str(source)):
            raise SystemExit(f"bench_figures: timed {runs[0]['source']}, not the ese_toolkit of {source}")
        imports = [_child(files, ref, "import", Path(tmp), 1, source) for _ in range(args.repeat)]
        best = {k: min(r[k] for r in runs) for k in ("cold", "cold_cpu", "warm", "warm_cpu", "report")}
        imp = min(r["import"] for r in imports), min(r["import_cpu"] for r in imports)
        print(f"\n{'what':44s} {'wall s':>8s} {'CPU s':>8s}")
        print(f"{'cold: first call, matplotlib import included':44s} {best['cold']:8.3f} {best['cold_cpu']:8.3f}")
        print(f"{'  of which the matplotlib import alone':44s} {imp[0]:8.3f} {imp[1]:8.3f}")
        print(f"{'warm: second call in the process':44s} {best['warm']:8.3f} {best['warm_cpu']:8.3f}")
        for w in (1, 2):
            if f"warm_{w}" in runs[0]:
                t = min(r[f"warm_{w}"] for r in runs)
                print(f"{f'  warm, workers={w}':44s} {t:8.3f}")
        print(f"\n{'per kind, warm (best)':24s} {'make s':>8s} {'png s':>8s}")
        from ese_toolkit.plots import ANALYSIS_PLOTS

        for k in ANALYSIS_PLOTS:
            m, p = min(r[k][0] for r in runs), min(r[k][1] for r in runs)
            print(f"{k:24s} {m:8.3f} {p:8.3f}")
        print(f"{'report (embeds the PNGs)':24s} {best['report']:8.3f}")
        print(f"\n{'met' if best['cold'] <= 0.4 else 'NOT met':8s} cold <= 0.4 s: {best['cold']:.3f}")


if __name__ == "__main__":
    main()
