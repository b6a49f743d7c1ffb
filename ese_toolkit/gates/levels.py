"""One tile level of the bias gate: screen, t-test and constant-tile bound, corrected within the level.

:func:`test_level` tests the ``k x k`` tiles of a render set at a share of
alpha: tiles whose pooled skewness passes the screen (:mod:`.screen`) get a
Student or Welch t-test (:func:`.pixel.t_test`), tiles whose every pixel is
constant over the renders get the non-negativity bound (:mod:`.constant`),
the rest are untestable at this level. The p-values of the tested tiles are
corrected together (:data:`.corrections.CORRECTIONS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .corrections import correct
from .pixel import t_test
from .result import LevelResult
from .screen import POOL, PixelCumulants, pooled_skewness, renders_needed, skew_testable, z_for
from .threads import run_all

__all__ = ["LevelInput", "LevelRows", "row_bounds", "level_rows", "finish_level", "test_level", "covered_pixels"]


@dataclass(frozen=True, eq=False)
class LevelInput:
    """The arrays one level needs: the renders' moments at tile size ``tile`` and the reference at that size.

    ``ref_skew``/``ref_n_runs`` are the reference runs' skewness and count
    (Welch with reference runs: both means must pass the screen);
    ``pixel_var``/``pixel_skew`` the per-pixel moments the tile skewness is
    also pooled from (or ``pixels``, their block sums shared by every level:
    :class:`~.screen.PixelCumulants`, the same bits);
    ``constant``/``constant_log_bound`` flag the tiles whose every pixel is
    constant over the renders and their summed log bound;
    ``ref_tol`` is the reference's precision per tile (:mod:`.precision`).
    """

    tile: int
    n: int
    mean: np.ndarray
    var: np.ndarray
    skew: np.ndarray | None
    ref: np.ndarray
    ref_var: np.ndarray | None
    ref_n: int | None
    constant: np.ndarray
    constant_log_bound: np.ndarray | None
    ref_skew: np.ndarray | None = None
    ref_n_runs: int | None = None
    pixel_var: np.ndarray | None = None
    pixel_skew: np.ndarray | None = None
    ref_tol: np.ndarray | None = None
    pixels: PixelCumulants | None = None


def _screen(x: LevelInput, z: float, screen: bool | str, rows: tuple[int, int]) -> tuple[np.ndarray, np.ndarray | None]:
    """Testable varying elements of the rows and their pooled skewness (None without a screen; a string names its rule)."""
    a, e = rows
    varying = x.var[a:e] > 0
    if not screen or x.skew is None:
        return varying, None
    rule = screen if isinstance(screen, str) else None
    g = pooled_skewness(x.var, x.skew, n=x.n, k=x.tile, pixel_variance=x.pixel_var, pixel_skewness=x.pixel_skew, rule=rule, pixels=x.pixels,
                        rows=rows)
    ok = varying & skew_testable(g, x.n, z)
    if x.ref_skew is not None and x.ref_n_runs:
        gr = pooled_skewness(x.ref_var, x.ref_skew, n=x.ref_n_runs, rule=rule, rows=rows)
        ok &= skew_testable(gr, x.ref_n_runs, z) | ~(x.ref_var[a:e] > 0)
    return ok, g


@dataclass(frozen=True, eq=False)
class LevelRows:
    """The elementwise part of one level's test for the element rows ``start`` to ``stop`` (:func:`level_rows`).

    ``p_map``: raw p where tested (t-tested, or a constant tile judged by
    its bound), NaN elsewhere; ``t_map``: t where the renders vary;
    ``covered``: tested or equal to the reference; ``statistic``: the
    largest ``|t|`` of the t-tested elements (``None``: none);
    ``abs_skew``: the finite ``|g|`` of the varying elements, in C order
    (``None`` without a screen).
    """

    start: int
    stop: int
    p_map: np.ndarray
    t_map: np.ndarray
    covered: np.ndarray
    n_tested: int
    n_constant: int
    untestable: int
    statistic: float | None
    abs_skew: np.ndarray | None


def row_bounds(x: LevelInput, parts: int, *, screen: bool | str = True) -> list[tuple[int, int]]:
    """Up to ``parts`` row ranges of level ``x`` that :func:`level_rows` can test apart (aligned to the screen's blocks).

    Examples
    --------
    >>> v = np.ones((40, 3, 1))
    >>> row_bounds(LevelInput(2, 4, v, v, v, v, None, None, v > 0, None), 2)
    [(0, 24), (24, 40)]
    """
    h = x.mean.shape[0]
    align = 1
    if screen and x.skew is not None:
        align = max(1, POOL // x.tile)
        if x.ref_skew is not None and x.ref_n_runs:
            align = math.lcm(align, POOL)  # the reference runs' screen pools at the pixel block
    blocks = -(-h // align)
    step = -(-blocks // max(1, min(int(parts), blocks))) * align
    return [(a, min(a + step, h)) for a in range(0, h, step)]


def level_rows(x: LevelInput, rows: tuple[int, int], *, z: float, screen: bool | str = True) -> LevelRows:
    """Screen, t-test and constant-tile bound of the element rows ``rows`` of level ``x`` at the per-element ``z``.

    The screen runs first, so the t distribution's tail is evaluated only
    for the elements it lets through (elsewhere the p-value is not used).
    Every value is the one the whole level gives at those rows.
    """
    a, e = rows
    ok, g = _screen(x, z, screen, rows)
    sl = slice(a, e)
    cut = (lambda v: None if v is None else v[sl])
    t, p, zero, equal = t_test(x.mean[sl], x.var[sl], x.n, x.ref[sl], cut(x.ref_var), x.ref_n, cut(x.ref_tol), where=ok)
    lb = cut(x.constant_log_bound)
    const = zero & x.constant[sl] & ~equal & (lb is not None)
    p_const = np.exp(lb) if lb is not None else np.ones(p.shape)
    pv = np.where(ok, p, np.where(const, p_const, np.nan))
    varying = x.var[sl] > 0
    abs_skew = None
    if g is not None:
        gv = np.abs(g[varying])
        abs_skew = gv[np.isfinite(gv)]
    return LevelRows(
        a, e, pv, np.where(varying, t, np.nan), ok | (zero & equal), int(ok.sum()), int(const.sum()), int((varying & ~ok).sum()),
        float(np.nanmax(np.abs(t[ok]))) if ok.any() else None, abs_skew,
    )


def _joined(parts: list[LevelRows], name: str) -> np.ndarray:
    arrays = [getattr(r, name) for r in parts]
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays, axis=0)


def finish_level(x: LevelInput, parts: list[LevelRows], *, alpha: float, correction: str, z: float) -> tuple[LevelResult, np.ndarray]:
    """Join a level's :class:`LevelRows` (in row order), correct its p-values together; the result and its covered mask."""
    pv = _joined(parts, "p_map")
    adj = np.full(pv.shape, np.nan)
    tested = np.isfinite(pv)
    if tested.any():
        adj[tested] = correct(pv[tested], correction)
    n_tested = sum(r.n_tested for r in parts)
    stats = [r.statistic for r in parts if r.statistic is not None]
    need = None
    g99 = float("nan")
    skews = [r.abs_skew for r in parts if r.abs_skew is not None]
    gv = (skews[0] if len(skews) == 1 else np.concatenate(skews)) if skews else np.empty(0)
    if gv.size:
        g99 = float(np.quantile(gv, 0.99))
        need = renders_needed(g99, z)
    result = LevelResult(
        tile=x.tile,
        alpha=alpha,
        z=z,
        n_elements=int(x.mean.size),
        n_tested=n_tested,
        n_constant=sum(r.n_constant for r in parts),
        untestable=sum(r.untestable for r in parts),
        p_value=float(np.nanmin(adj)) if tested.any() else 1.0,
        failing=int(np.count_nonzero(adj < alpha)),
        statistic=float(np.nanmax(np.asarray(stats))) if stats else 0.0,
        skewness=g99,
        renders_needed=need,
        p_map=pv,
        p_adjusted=adj,
        t_map=_joined(parts, "t_map"),  # descriptive where untested: where the mean is off, and which way
    )
    return result, _joined(parts, "covered")


def test_level(x: LevelInput, *, alpha: float, correction: str, screen: bool | str = True, parts: int = 1) -> tuple[LevelResult, np.ndarray]:
    """Test one level; return its :class:`LevelResult` and the element mask it covers (tested or equal).

    ``parts``: test that many row ranges of the level on threads
    (:func:`~.threads.run_all`; the same bits).
    """
    z = z_for(alpha, x.mean.size)
    bounds = row_bounds(x, parts, screen=screen)
    rows = run_all([lambda b=b: level_rows(x, b, z=z, screen=screen) for b in bounds])
    return finish_level(x, rows, alpha=alpha, correction=correction, z=z)


def covered_pixels(covered: np.ndarray, k: int, shape: tuple[int, int]) -> np.ndarray:
    """Expand an element mask of ``k x k`` tiles to ``H x W`` (any channel covered)."""
    c = np.asarray(covered).all(axis=2) if covered.ndim == 3 else np.asarray(covered)
    return np.repeat(np.repeat(c, k, axis=0), k, axis=1)[: shape[0], : shape[1]]
