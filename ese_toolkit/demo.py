"""The main job, end to end: render MC and MCMC on the toy scene, analyse both, compare.

``run_demo()`` renders ``pt`` (a path tracer: Monte Carlo, independent pixels)
and ``mcmc`` (primary-sample-space Metropolis, PSSMLT) with the bundled C toy
integrator, analyses both against the exact reference, and writes a
side-by-side report: both ensembles in one figure, both SDpp images on a
shared scale, and a table of RMSE, s and t (raw MSE) with ``E[MSE] x mean
time`` (MSE·s, the equal-time figure). The spectra are time-normalised (power
x s), so the two ensembles compare at equal render time. It reproduces the poster's
reading: MCMC puts more error at low frequencies (correlated pixels), MC is
flat.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any


from ._validate import check_positive_int
from .errors import InputError

__all__ = ["DEMO_ALGORITHMS", "DemoResult", "run_demo", "low_high_ratio"]

#: The algorithms the demo compares.
DEMO_ALGORITHMS = ("pt", "mcmc")
_MARKER = ".ese-demo"


@dataclass(frozen=True)
class DemoResult:
    """What the demo made: the analyses, the comparison table and the report."""

    out: Path
    analyses: tuple[Any, ...]
    table: Any
    report: Path
    figure: Path


def low_high_ratio(analysis: Any, *, low: float = 0.05, high: float = 0.25) -> float:
    """Mean ensemble power at ``0 < f <= low`` over mean power at ``f >= high`` (cycles/pixel).

    Near 1 for white (MC) error; well above 1 when pixels are correlated (MCMC).
    """
    f = analysis.frequencies
    p = analysis.band("mean")
    lo = (f > 0) & (f <= low)
    hi = f >= high
    return float(p[lo].mean() / p[hi].mean())


def _prepare(out: Path) -> None:
    if out.exists() and any(out.iterdir()) and not (out / _MARKER).exists():
        raise InputError(f"{out} exists and is not an ese demo folder; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / _MARKER).write_text("written by `ese demo`; safe to delete\n")


def run_demo(
    out: str | PathLike = "ese-demo",
    *,
    runs: int = 300,
    spp: int = 1,
    width: int = 128,
    height: int = 128,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
) -> DemoResult:
    """Render, analyse and compare ``pt`` and ``mcmc`` on the toy scene.

    Parameters
    ----------
    out
        Folder for everything (created; a previous demo there is replaced).
    runs
        Short renders per algorithm.
    spp
        Samples per pixel per short render (``mcmc``: mutations per pixel).
    width, height
        Image size.
    seed
        Base seed; run ``k`` of each algorithm gets its own stream.
    workers
        Processes for rendering and analysis; ``None``: all cores.
    progress
        Show progress bars.

    Returns
    -------
    DemoResult
        ``table`` has one row per algorithm: ``algorithm, n, rmse, s, t,
        expected_mse, low, high`` (raw MSE), ``mse_x_mean_time`` (MSE·s, NaN
        without times), ``low_high_ratio``.
    """
    import pandas as pd

    from .plots import plot_ese
    from .report import write_report

    runs = check_positive_int("runs", runs, minimum=2)
    spp = check_positive_int("spp", spp)
    width = check_positive_int("width", width, minimum=8)
    height = check_positive_int("height", height, minimum=8)
    root = Path(out)
    _prepare(root)
    analyses = [_render_and_analyse(root, algo, runs=runs, spp=spp, width=width, height=height, seed=seed, workers=workers, progress=progress)
                for algo in DEMO_ALGORITHMS]
    rows = [_table_row(res) for res in analyses]
    import matplotlib.pyplot as plt

    fig = plot_ese(analyses, title=f"toy scene, {width}x{height}: pt (MC) vs mcmc (PSSMLT)")
    figure = root / "ese.png"
    fig.savefig(figure, dpi=150)
    plt.close(fig)
    report = write_report(analyses, root / "report.html")
    table = pd.DataFrame(rows)
    table.to_csv(root / "table.csv", index=False)
    return DemoResult(root, tuple(analyses), table, report, figure)


def _render_and_analyse(root: Path, algo: str, *, runs: int, spp: int, width: int, height: int, seed: int, workers: int | None, progress: bool) -> Any:
    """One algorithm of the demo: its toy render folder, its analysis (saved in ``root/analysis-<algo>``)."""
    from .analysis import analyze
    from .render.toy import render_folder

    folder = render_folder(root / algo, algorithm=algo, runs=runs, spp=spp, width=width, height=height,
                           seed=seed, workers=workers, progress=progress, overwrite=True)
    res = analyze(folder, name=algo, workers=workers, progress=progress)  # times known: equal-time spectra, the poster's
    res.save(root / f"analysis-{algo}")
    return res


def _table_row(res: Any) -> dict[str, Any]:
    """One row of ``table.csv``: the algorithm's RMSE, s, t, raw ``E[MSE]`` with its interval, ``E[MSE] x mean time`` and low/high ratio."""
    e = res.expected_mse
    t = f"{res.mean_spp:g}x{res.mean_time_s * 1e3:.3g}ms" if res.mean_time_s is not None and res.mean_spp is not None else ""
    return {
        "algorithm": res.name, "n": res.n, "rmse": res.rmse, "s": res.rmse_sd, "t": t,
        "expected_mse": e.value, "low": e.low, "high": e.high,
        "mse_x_mean_time": res.mse_x_mean_time.value if res.mse_x_mean_time is not None else float("nan"),
        "low_high_ratio": low_high_ratio(res),
    }
