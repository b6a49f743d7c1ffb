"""The tile-level family of :func:`~ese_toolkit.gates.check`: every level's test from what the levels share, computed once.

:func:`test_tile_levels` tests the levels that fit the image, each at a
Bonferroni share of alpha (:func:`~.levels.test_level`). What does not
depend on the level is computed once per run (:class:`PixelShared`): the
pixels' cumulants and their block sums for the pooled-skewness screen
(:class:`~.screen.PixelCumulants`), and the constant-region bound, evaluated
only at the pixels no render varies in. The levels then run on a small
thread pool (:mod:`.threads`; numpy and ``scipy.special`` release the GIL),
the largest first. Every number is the same, bit for bit, as testing the
levels one after the other from scratch: the shared arrays are the very
arrays each level computed, and all the work is elementwise or a tile sum
of the same array.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .accumulate import tile_sums
from .constant import constant_log_bound
from .levels import LevelInput, LevelRows, covered_pixels, finish_level, level_rows, row_bounds
from .pixel import tile_means
from .result import LevelResult
from .screen import POOL, PixelCumulants, z_for
from .threads import THREADS, run_all

__all__ = ["SPLIT_ELEMENTS", "PixelShared", "levels_for", "test_tile_levels"]


def levels_for(levels: Sequence[int], shape: tuple[int, int]) -> list[int]:
    """The tile sizes of ``levels`` with at least 2 x 2 tiles in an ``H x W`` image (always size 1; else the smallest).

    Examples
    --------
    >>> levels_for((1, 2, 4, 8, 16, 32, 64), (100, 70))
    [1, 2, 4, 8, 16, 32]
    """
    out = [k for k in levels if k == 1 or min(shape) >= 2 * k]
    return out or [min(levels)]


@dataclass(frozen=True, eq=False)
class PixelShared:
    """What every tile level of one run uses: the renders' and the reference's pixels, and the constant-region bound.

    ``log_bound`` is the per-pixel log bound of :func:`~.constant.constant_log_bound`
    where no render varies and 0 where they do (``None``: negative values,
    constant tiles are not judged); ``constant_pixels`` whether any pixel is
    constant over the renders; ``abs_is_ref``: the reference has no negative
    values (nor ``-0.0``), so its absolute value is itself.
    """

    mean: np.ndarray
    variance: np.ndarray
    skewness: np.ndarray | None
    reference: np.ndarray
    varying: np.ndarray
    constant_pixels: bool
    log_bound: np.ndarray | None
    pixels: PixelCumulants | None
    abs_is_ref: bool

    def constant_tiles(self, k: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Per ``k x k`` tile: whether every pixel is constant over the renders, and the summed log bound.

        The bits of :func:`~.constant.tile_constant_log_bound`; without a
        constant pixel, no tile is constant and the sums are 0.
        """
        if not self.constant_pixels:
            h, w, c = self.mean.shape
            size = (-(-h // k), -(-w // k), c)
            return np.zeros(size, dtype=bool), None if self.log_bound is None else np.zeros(size)
        lb = self.log_bound if self.log_bound is not None else np.zeros(self.mean.shape)
        if k == 1:
            const, lsum = ~self.varying, lb
        else:
            const, lsum = tile_sums(self.varying.astype(np.float64), k)[0] == 0, tile_sums(lb, k)[0]
        return const, (lsum if self.log_bound is not None else None)


def _shared(s: Any, r: Any, *, max_value: float | None, precision: float, screen: bool | str,
            pixels: PixelCumulants | None = None) -> tuple[PixelShared, tuple[str, ...]]:
    """The per-pixel arrays every level uses (the renders' moments at size 1, the reference, the bound), and a note."""
    pm = s.moments
    m1, v1, g1 = pm.at_tile(1)
    ref1 = r.at(1)[0]
    varying = v1 > 0
    constant = not bool(varying.all())
    logb, notes = None, ()
    if pm.min_value >= 0 and float(np.min(ref1)) >= 0:
        logb = np.zeros(m1.shape)
        if constant:
            bound = max_value if max_value is not None else max(pm.max_value, r.max_value)
            b = max(float(bound), float(np.nanmax(ref1)) if ref1.size else 0.0)
            c = ~varying
            tol = precision * np.abs(ref1[c]) if precision else None
            logb[c] = constant_log_bound(m1[c], ref1[c], pm.n, b, tol=tol)
    else:
        notes = ("negative values: the constant-region bound needs non-negative estimates, constant tiles are not judged",)
    if pixels is None and screen and g1 is not None:
        pixels = PixelCumulants(v1, g1)
    elif not screen or g1 is None:
        pixels = None
    abs_is_ref = r.runs is None and not bool(np.signbit(ref1).any())
    return PixelShared(m1, v1, g1, ref1, varying, constant, logb, pixels, abs_is_ref), notes


def _level_input(s: Any, r: Any, sh: PixelShared, k: int, precision: float) -> LevelInput:
    """Level ``k``'s arrays: the renders' and the reference's moments at that size, the constant tiles, the tolerance."""
    pm = s.moments
    m, v, g = pm.at_tile(k)
    rm, rv, rg = r.at(k)
    const, lb = sh.constant_tiles(k)
    tol = None
    if precision:
        tol = precision * (rm if sh.abs_is_ref else tile_means(np.abs(sh.reference), k))
    return LevelInput(k, pm.n, m, v, g, rm, rv, r.n if rv is not None else None, const, lb, rg, r.n if rg is not None else None,
                      sh.variance, sh.skewness, tol, sh.pixels)


#: Elements from which a level is tested in row ranges on several threads.
SPLIT_ELEMENTS = 200_000


def test_tile_levels(s: Any, r: Any, levels: Sequence[int], *, alpha: float, correction: str, screen: bool | str,
                     max_value: float | None, precision: float = 0.0,
                     pixels: PixelCumulants | None = None) -> tuple[list[LevelResult], np.ndarray, tuple[str, ...]]:
    """Every level's result (with its coverage), the ``H x W`` mask of pixels some level covers, and notes for the messages.

    ``s``/``r``: the renders' moments (:class:`~.inputs.GateRenders`) and the
    reference (:class:`~.inputs.ReferenceSet`); each level that fits the
    image (:func:`levels_for`) is tested at ``alpha / L``. ``pixels``: the
    :class:`~.screen.PixelCumulants` of the renders' pixel moments, when the
    caller has them (the whole-image test shares them). Three rounds on
    the thread pool: the levels' inputs (the reference's tile means, the
    pixels' block sums), the row ranges of every level (a level of more than
    :data:`SPLIT_ELEMENTS` elements in :data:`~.threads.THREADS` ranges),
    then each level's correction and coverage.
    """
    sh, notes = _shared(s, r, max_value=max_value, precision=precision, screen=screen, pixels=pixels)
    ks = levels_for(levels, s.shape)
    alpha_k = alpha / len(ks)  # Bonferroni over the levels that fit the image
    sizes = sorted({k * max(1, POOL // k) for k in ks}) if sh.pixels is not None else []
    pre = [lambda k=k: _level_input(s, r, sh, k, precision) for k in ks] + [lambda z=z: sh.pixels.block_sums(z) for z in sizes]
    xs = run_all(pre)[: len(ks)]
    zs = [z_for(alpha_k, x.mean.size) for x in xs]
    tasks = [(i, b) for i, x in enumerate(xs) for b in row_bounds(x, THREADS if x.mean.size >= SPLIT_ELEMENTS else 1, screen=screen)]
    order = sorted(range(len(tasks)), key=lambda j: -(tasks[j][1][1] - tasks[j][1][0]) * xs[tasks[j][0]].mean[0].size)
    got = run_all([lambda i=i, b=b: level_rows(xs[i], b, z=zs[i], screen=screen) for i, b in (tasks[j] for j in order)])
    by_level: list[list[LevelRows]] = [[] for _ in ks]
    for j, rows in sorted(zip(order, got), key=lambda t: t[0]):
        by_level[tasks[j][0]].append(rows)

    def finish(i: int) -> tuple[LevelResult, np.ndarray]:
        res, cov = finish_level(xs[i], by_level[i], alpha=alpha_k, correction=correction, z=zs[i])
        pix = covered_pixels(cov, ks[i], s.shape)
        return replace(res, coverage=float(pix.mean())), pix

    done = run_all([lambda i=i: finish(i) for i in range(len(ks))])
    covered = np.zeros(s.shape, bool)
    for _, pix in done:
        covered |= pix
    return [res for res, _ in done], covered, notes
