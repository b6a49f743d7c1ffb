"""Budget figures: the proxy prediction E[MSE]/k against budget, and the poster's error-expectation figure."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._validate import check_choice
from ..errors import InputError
from .layout import fit_axes, wrap_to
from .style import BUDGETS, COLORS, as_list, color_of, column_axes, figure_width, log_axis, log_or_note, place_legend, positive, styled

__all__ = ["plot_convergence", "plot_error_expectation", "prediction_refused"]

#: Drawn in the convergence figure of a single analysis instead of a line.
SINGLE_NOTE = "one analysis: its prediction E[MSE]/k is a slope -1 line through its dot; lines are drawn when two or more are compared"


def prediction_refused(analysis: Any) -> str | None:
    """Why the proxy's ``E[MSE] / k`` line means nothing for this analysis (``None`` when it is drawn).

    The rule: no line for renders that do not vary (every render alike:
    ``variance == 0``) or are not independent (the independence check),
    nor for a biased set, whose bias² interval (:mod:`ese_toolkit.analysis.bias`)
    lies above 0: averaging ``k`` of its renders gives ``bias² + variance / k``,
    which levels off at ``bias²`` instead of falling as ``1 / k``.
    """
    ind = analysis.options.get("independence") or {}
    b2, var = analysis.bias_variance
    if not var > 0:
        return "the renders do not vary (identical): nothing converges"
    if ind.get("independent") is False:
        return "the renders are not independent"
    if math.isfinite(b2.low) and b2.low > 0:
        return f"biased: bias\u00b2 {b2.value:.3g} [{b2.low:.3g}, {b2.high:.3g}] > 0, so E[MSE] levels off instead of falling as 1/k"
    return None


def _resolve_budget(analyses: Sequence[Any], budget: str) -> str:
    check_choice("budget", budget, BUDGETS)
    if budget == "auto":
        if all(a.mean_time_s is not None for a in analyses):
            return "seconds"
        if all(a.mean_spp is not None for a in analyses):
            return "samples"
        return "renders"
    for a in analyses:
        if budget == "seconds" and a.mean_time_s is None:
            raise InputError(f"budget 'seconds' needs every render's time; {a.name!r} lacks it (use --budget samples or renders)")
        if budget == "samples" and a.mean_spp is None:
            raise InputError(f"budget 'samples' needs every render's spp; {a.name!r} lacks it (use --budget seconds or renders)")
    return budget


def _base_budget(analysis: Any, budget: str) -> float:
    return {"seconds": analysis.mean_time_s, "samples": analysis.mean_spp}.get(budget) or 1.0


@styled
def plot_convergence(
    analyses: Any,
    *,
    budget: str = "auto",
    k_max: float = 1000.0,
    ax: Any = None,
    width: str | float | None = None,
) -> Any:
    """Predicted expected MSE against budget, from the proxy, log-log.

    The proxy with ``k`` times one short render's budget ``b`` has expected
    MSE ``E / k`` for an unbiased algorithm (:meth:`Analysis.proxy_prediction`),
    so each analysis is a line of slope -1 through ``(b, E)`` with its
    confidence band ``[low / k, high / k]``. With ``budget="seconds"`` the
    lines of several algorithms answer the equal-time question the paper
    replaces (which algorithm is better after T seconds), without equal-time
    renders. The E[MSE] is the plain MSE in every analysis. The
    prediction is only as good as the 1/k rate: biased or merely consistent
    algorithms (MCMC with a finite-budget normalisation) converge slower.

    Where it means something (:func:`prediction_refused`): lines are drawn
    only when two or more analyses are compared, and only for those whose
    renders vary, are independent and show no bias (their bias² interval
    reaches 0); the others keep their dot (``E[MSE]`` with its interval)
    and the legend says why they have no line. A single analysis is its dot
    and a note.

    Parameters
    ----------
    analyses
        One or more analyses.
    budget
        ``"samples"`` (``k * spp``), ``"seconds"`` (``k * t``), ``"renders"``
        (``k``) or ``"auto"`` (see :data:`BUDGETS`).
    k_max
        Largest budget multiple drawn, relative to the largest base budget.
    ax
        Axes to draw into; default: a new figure.
    width
        Figure width for a new figure.

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    .. [1] A. Celarek et al. Quantifying the Error of Light Transport
       Algorithms. CGF 38(4), EGSR 2019, section 3 (the proxy algorithm).
    """
    items = as_list(analyses)
    kind = _resolve_budget(items, budget)
    try:
        k_top = float(k_max)
    except (TypeError, ValueError):
        raise InputError(f"k_max must be a number > 1; got {k_max!r}") from None
    if not (math.isfinite(k_top) and k_top > 1):
        raise InputError(f"k_max must be a number > 1; got {k_max!r}")
    ax, own = column_axes(ax, width)
    bases = [_base_budget(a, kind) for a in items]
    x_max = max(bases) * k_top
    for i, (a, b) in enumerate(zip(items, bases)):
        _draw_prediction(ax, a, b, x_max, color_of(i), compared=len(items) > 1)
    if len(items) == 1:
        ax.text(0.5, 0.04, wrap_to(SINGLE_NOTE, 0.8 * ax.figure.get_figwidth(), 6.0), transform=ax.transAxes, ha="center", va="bottom",
                fontsize=6.0, color="0.3", gid="single-note")
        ax.set_xlim(bases[0] / 3.0, bases[0] * 3.0)
    ax.set_xscale("log")
    log_axis(ax.xaxis)
    log_or_note(ax, [a.expected_mse.value for a in items])
    ax.set_xlabel(BUDGETS[kind])
    ax.set_ylabel("predicted expected MSE (raw)")
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    conf = items[0].expected_mse.confidence
    place_legend(ax, own, title=f"proxy prediction E[MSE] / k, {conf:.0%} band (unbiased, varying, independent sets); "
                                f"dot: one short render with its E[MSE] interval")
    return ax.figure


def _draw_prediction(ax: Any, a: Any, b: float, x_max: float, c: str, *, compared: bool) -> None:
    """One analysis: its dot (E[MSE] with its interval) and, where it means something, the line E/k with its band."""
    e = a.expected_mse
    why = prediction_refused(a) if compared else None
    if compared and why is None:
        x = np.geomspace(b, x_max, 64)
        pred = a.proxy_prediction(x / b)
        ax.fill_between(x, [p.low for p in pred], [p.high for p in pred], color=c, alpha=0.2, linewidth=0)
        ax.plot(x, [p.value for p in pred], color=c, linewidth=1.4, gid=f"convergence:{a.name}")
    err = [[max(e.value - e.low, 0.0)], [max(e.high - e.value, 0.0)]] if math.isfinite(e.low) and math.isfinite(e.high) else None
    dot = ax.errorbar([b], [e.value], yerr=err, fmt="o", color=c, markersize=3, capsize=2, label=a.name + (f" (no line: {why})" if why else ""))
    dot.lines[0].set_gid(f"dot:{a.name}")


@styled
def plot_error_expectation(table: Any, *, ax: Any = None, title: str | None = None, width: str | float | None = None) -> Any:
    """The poster's "Error expectation" figure from :func:`ese_toolkit.experiments.error_expectation`.

    Three curves on log-log axes: the closed form ``Var / N`` (A), the
    traditional squared error of one ``N``-sample run (B, unstable), and the
    proxy's estimate (C, which follows A).

    Parameters
    ----------
    table
        A DataFrame with columns ``N``, ``closed_form``, ``traditional``, ``proxy``.
    ax
        Axes to draw into; default: a new figure.
    title
        Axes title.
    width
        Figure width for a new figure.

    Returns
    -------
    matplotlib.figure.Figure

    References
    ----------
    .. [1] A. Celarek. Quantifying the Convergence of Light-Transport
       Algorithms (poster), "Contribution: Error expectation".
    """
    cols = ("N", "closed_form", "traditional", "proxy")
    missing = [c for c in cols if c not in getattr(table, "columns", ())]
    if missing:
        raise InputError(f"expected a table with columns {', '.join(cols)}; missing {', '.join(missing)}")
    ax, own = column_axes(ax, width, height=figure_width(width, "column") * 0.72)
    n = table["N"].to_numpy(dtype=float)
    ax.plot(n, positive(table["traditional"].to_numpy(dtype=float)), color="0.55", linewidth=0.7, label="B: MSE of one N-sample run", gid="traditional")
    ax.plot(n, positive(table["proxy"].to_numpy(dtype=float)), color=COLORS[1], linewidth=1.3, label="C: proxy estimate mean((f - I)^2) / N", gid="proxy")
    ax.plot(n, table["closed_form"].to_numpy(dtype=float), color="k", linewidth=1.0, linestyle="--", label="A: closed form Var / N", gid="closed_form")
    ax.set_xscale("log")
    ax.set_yscale("log")
    log_axis(ax.xaxis)
    log_axis(ax.yaxis)
    ax.set_xlabel("samples N")
    ax.set_ylabel("MSE")
    ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
    if title:
        ax.set_title(title)
    ax.legend(loc="lower left")
    if own:
        fit_axes(ax.figure, ax)
    return ax.figure
