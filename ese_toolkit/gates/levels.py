"""One tile level of the bias gate: screen, t-test and constant-tile bound, corrected within the level.

:func:`test_level` tests the ``k x k`` tiles of a render set at a share of
alpha: tiles whose pooled skewness passes the screen (:mod:`.screen`) get a
Student or Welch t-test (:func:`.pixel.t_test`), tiles whose every pixel is
constant over the renders get the non-negativity bound (:mod:`.constant`),
the rest are untestable at this level. The p-values of the tested tiles are
corrected together (:data:`.corrections.CORRECTIONS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .corrections import correct
from .pixel import t_test
from .result import LevelResult
from .screen import pooled_skewness, renders_needed, skew_testable, z_for

__all__ = ["LevelInput", "test_level", "covered_pixels"]


@dataclass(frozen=True, eq=False)
class LevelInput:
    """The arrays one level needs: the renders' moments at tile size ``tile`` and the reference at that size.

    ``ref_skew``/``ref_n_runs`` are the reference runs' skewness and count
    (Welch with reference runs: both means must pass the screen);
    ``pixel_var``/``pixel_skew`` the per-pixel moments the tile skewness is
    also pooled from;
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


def _screen(x: LevelInput, z: float, screen: bool | str) -> tuple[np.ndarray, np.ndarray | None]:
    """Testable varying elements and the pooled skewness (None without a screen; a string names its rule)."""
    varying = x.var > 0
    if not screen or x.skew is None:
        return varying, None
    rule = screen if isinstance(screen, str) else None
    g = pooled_skewness(x.var, x.skew, n=x.n, k=x.tile, pixel_variance=x.pixel_var, pixel_skewness=x.pixel_skew, rule=rule)
    ok = varying & skew_testable(g, x.n, z)
    if x.ref_skew is not None and x.ref_n_runs:
        gr = pooled_skewness(x.ref_var, x.ref_skew, n=x.ref_n_runs, rule=rule)
        ok &= skew_testable(gr, x.ref_n_runs, z) | ~(x.ref_var > 0)
    return ok, g


def test_level(x: LevelInput, *, alpha: float, correction: str, screen: bool | str = True) -> tuple[LevelResult, np.ndarray]:
    """Test one level; return its :class:`LevelResult` and the element mask it covers (tested or equal)."""
    t, p, zero, equal = t_test(x.mean, x.var, x.n, x.ref, x.ref_var, x.ref_n, x.ref_tol)
    z = z_for(alpha, x.mean.size)
    ok, g = _screen(x, z, screen)
    const = zero & x.constant & ~equal & (x.constant_log_bound is not None)
    p_const = np.exp(x.constant_log_bound) if x.constant_log_bound is not None else np.ones(p.shape)
    pv = np.where(ok, p, np.where(const, p_const, np.nan))
    adj = np.full(pv.shape, np.nan)
    tested = np.isfinite(pv)
    if tested.any():
        adj[tested] = correct(pv[tested], correction)
    failing = np.nan_to_num(adj, nan=1.0) < alpha
    tt = np.where(ok, t, np.nan)
    varying = x.var > 0
    untestable = varying & ~ok
    need = None
    g99 = float("nan")
    if g is not None and varying.any():
        gv = np.abs(g[varying])
        gv = gv[np.isfinite(gv)]
        if gv.size:
            g99 = float(np.quantile(gv, 0.99))
            need = renders_needed(g99, z)
    result = LevelResult(
        tile=x.tile,
        alpha=alpha,
        z=z,
        n_elements=int(x.mean.size),
        n_tested=int(ok.sum()),
        n_constant=int(const.sum()),
        untestable=int(untestable.sum()),
        p_value=float(np.nanmin(adj)) if tested.any() else 1.0,
        failing=int(failing.sum()),
        statistic=float(np.nanmax(np.abs(tt))) if ok.any() else 0.0,
        skewness=g99,
        renders_needed=need,
        p_map=pv,
        p_adjusted=adj,
        t_map=np.where(x.var > 0, t, np.nan),  # descriptive where untested: where the mean is off, and which way
    )
    return result, ok | (zero & equal)


def covered_pixels(covered: np.ndarray, k: int, shape: tuple[int, int]) -> np.ndarray:
    """Expand an element mask of ``k x k`` tiles to ``H x W`` (any channel covered)."""
    c = np.asarray(covered).all(axis=2) if covered.ndim == 3 else np.asarray(covered)
    return np.repeat(np.repeat(c, k, axis=0), k, axis=1)[: shape[0], : shape[1]]
