r"""Self-convergence of one render set: ``E[MSE_k] = b^2 + v / k``.

The renders are averaged in disjoint groups of ``k = 1, 2, 4, ...`` renders
and each group mean is compared with the reference:
``MSE_k = mean over pixels of (mean of k errors)^2``. For independent renders
with per-pixel bias ``d_p`` and variance ``s_p^2``,

.. math::

    E[\mathrm{MSE}_k] = \underbrace{\overline{d^2}}_{b^2} + \frac{\overline{s^2}}{k},

so an unbiased algorithm (and an exact reference) gives ``b^2 = 0``: the
curve falls as ``1/k``. A biased one levels off at ``b^2``, the image-wide
squared bias (reference noise included). No per-pixel test is involved.

Streaming. :class:`SelfConvergenceAccumulator` is a binary counter of groups:
level ``j`` holds groups of ``2^j`` renders, and at most one pending group sum
per level waits for its partner, so memory is one image per level (``log2
N`` images), never the renders. Two accumulators merge by binary addition
(pending groups of equal level pair up), so chunks read by separate
processes combine into the same groups a single pass would form, up to the
order of the groups.

Fit and interval. The levels ``k <= N/4`` are used (at least 4 groups each).
``b^2`` and ``v`` come from weighted least squares of the level means on
``[1, 1/k]``, weights ``G_k / s_k^2`` (``G_k`` groups, ``s_k^2`` the sample
variance of their MSE). The interval is a delete-one-block jackknife [1]_
over the groups of the top level (each a block of ``N/4`` or fewer renders,
holding whole groups of every lower level), with Student-t quantiles on
``G - 1`` degrees of freedom.

References
----------
.. [1] B. Efron, C. Stein. The jackknife estimate of variance. Annals of
   Statistics 9(3), 1981; M. H. Quenouille. Notes on bias in estimation.
   Biometrika 43, 1956.
.. [2] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validate import check_probability
from ..errors import InputError
from ..stats import Interval

__all__ = [
    "SelfConvergenceAccumulator",
    "SelfConvergence",
    "fit_floor",
    "MIN_RENDERS_SELF",
    "bias_message",
    "accumulator_from_arrays",
]

#: Fewest renders for a self-convergence fit (levels 1, 2 with 4 groups each at least).
MIN_RENDERS_SELF = 8

_METHOD = "WLS fit of E[MSE_k] = b^2 + v/k over disjoint k-groups (k = 1, 2, 4, ... <= N/4); interval: delete-one-block jackknife over the top-level groups, Student t"


class SelfConvergenceAccumulator:
    """Streaming, mergeable MSE of disjoint k-averages of renders against a reference.

    Parameters
    ----------
    reference
        The reference as a scalar image (``H x W``) or ``H x W x C``; every
        :meth:`add` takes an image of the same shape (e.g. through
        :func:`ese_toolkit.color.to_scalar`).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> acc, other = SelfConvergenceAccumulator(np.zeros((8, 8))), SelfConvergenceAccumulator(np.zeros((8, 8)))
    >>> for i in range(40): (acc if i < 25 else other).add(rng.normal(0, 1, (8, 8)))
    >>> acc.merge(other)
    >>> acc.n, [len(m) for m in acc.group_mse][:4]
    (40, [40, 20, 10, 5])
    """

    def __init__(self, reference: np.ndarray) -> None:
        self.reference = np.array(reference, dtype=np.float64)
        self.n = 0
        self.group_mse: list[list[float]] = []
        self.parent: list[list[int]] = []
        self._pending: list[tuple[np.ndarray, int] | None] = []

    # -- building ----------------------------------------------------------
    def _level(self, j: int) -> None:
        while len(self.group_mse) <= j:
            self.group_mse.append([])
            self.parent.append([])
            self._pending.append(None)

    def _new_group(self, j: int, total: np.ndarray) -> int:
        self._level(j)
        # MSE of the group mean total / 2^j: scaling by a power of two is exact; einsum sums the squares
        # in one pass without BLAS (a multithreaded BLAS dot stalls on a busy machine)
        r = total.reshape(-1)
        self.group_mse[j].append(float(np.einsum("i,i->", r, r)) / (4.0**j * max(r.size, 1)))
        self.parent[j].append(-1)
        return len(self.group_mse[j]) - 1

    def _pair(self, j: int, a: tuple[np.ndarray, int], b: tuple[np.ndarray, int]) -> tuple[np.ndarray, int]:
        total = a[0] + b[0]
        g = self._new_group(j + 1, total)
        self.parent[j][a[1]] = self.parent[j][b[1]] = g
        return total, g

    def _carry(self, j: int, group: tuple[np.ndarray, int]) -> None:
        while True:
            self._level(j)
            waiting = self._pending[j]
            if waiting is None:
                self._pending[j] = group
                return
            self._pending[j] = None
            group = self._pair(j, waiting, group)
            j += 1

    def add(self, image: np.ndarray) -> None:
        """Fold in one render (the same shape and colour mode as the reference)."""
        x = np.asarray(image, dtype=np.float64)
        if x.shape != self.reference.shape:
            raise ValueError(f"expected an image of shape {self.reference.shape}; got {x.shape}")
        e = x - self.reference
        self.n += 1
        self._carry(0, (e, self._new_group(0, e)))

    def merge(self, other: SelfConvergenceAccumulator) -> None:
        """Add ``other``'s renders (binary addition of the pending groups); ``other`` is left unchanged."""
        if other.reference.shape != self.reference.shape:
            raise ValueError(f"cannot merge shape {other.reference.shape} into {self.reference.shape}")
        self._level(len(other.group_mse) - 1)
        off = [len(m) for m in self.group_mse] + [0]
        for j, (m, par) in enumerate(zip(other.group_mse, other.parent)):
            self.group_mse[j] += m
            self.parent[j] += [p + off[j + 1] if p >= 0 else -1 for p in par]
        self.n += other.n
        carry = None
        j = 0
        while j < len(self._pending) or carry is not None:
            self._level(j)
            theirs = other._pending[j] if j < len(other._pending) else None
            cands = [c for c in (self._pending[j], None if theirs is None else (theirs[0], theirs[1] + off[j]), carry) if c is not None]
            carry = None
            if len(cands) >= 2:
                carry = self._pair(j, cands[0], cands[1])
                cands = cands[2:]
            self._pending[j] = cands[0] if cands else None
            j += 1

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The state as plain arrays (the cache form; the reference is kept as its shape only)."""
        d = {f"{prefix}n": np.asarray(self.n), f"{prefix}shape": np.asarray(self.reference.shape, dtype=np.int64),
             f"{prefix}levels": np.asarray(len(self.group_mse))}
        for j, (m, par, pend) in enumerate(zip(self.group_mse, self.parent, self._pending)):
            d[f"{prefix}mse{j}"] = np.asarray(m, dtype=np.float64)
            d[f"{prefix}parent{j}"] = np.asarray(par, dtype=np.int64)
            if pend is not None:
                d[f"{prefix}pending{j}"], d[f"{prefix}pending_index{j}"] = pend[0], np.asarray(pend[1])
        return d

    @classmethod
    def from_arrays(cls, d: Any, prefix: str = "") -> SelfConvergenceAccumulator:
        """The inverse of :meth:`to_arrays` (its reference is zeros: it can merge, not add)."""
        acc = cls(np.zeros(tuple(int(x) for x in d[f"{prefix}shape"])))
        acc.n = int(d[f"{prefix}n"])
        for j in range(int(d[f"{prefix}levels"])):
            acc.group_mse.append([float(x) for x in d[f"{prefix}mse{j}"]])
            acc.parent.append([int(x) for x in d[f"{prefix}parent{j}"]])
            key = f"{prefix}pending{j}"
            acc._pending.append((d[key], int(d[f"{prefix}pending_index{j}"])) if key in d else None)
        return acc

    # -- result ------------------------------------------------------------
    def blocks(self, top: int) -> list[np.ndarray]:
        """Per level ``0..top``: the top-level group (block) each group belongs to, ``-1`` for none."""
        out = [np.arange(len(self.group_mse[top]))]
        for j in range(top - 1, -1, -1):
            par = np.asarray(self.parent[j], dtype=np.int64)
            up = out[0]
            out.insert(0, np.where(par >= 0, up[np.clip(par, 0, max(len(up) - 1, 0))] if len(up) else -1, -1))
        return out

    def result(self, *, confidence: float = 0.95) -> SelfConvergence:
        """Fit ``b^2 + v/k`` (see :func:`fit_floor`)."""
        return fit_floor(self, confidence=confidence)


def accumulator_from_arrays(d: Any, *, prefix: str = "") -> SelfConvergenceAccumulator | None:
    """The accumulator :meth:`SelfConvergenceAccumulator.to_arrays` wrote under ``prefix``, or ``None`` when there is none."""
    return SelfConvergenceAccumulator.from_arrays(d, prefix) if f"{prefix}n" in d else None


def _fit(levels: list[np.ndarray], ks: np.ndarray) -> tuple[float, float]:
    """WLS of the level means on ``[1, 1/k]``: ``(b2, v)``."""
    m = np.array([x.mean() for x in levels])
    g = np.array([len(x) for x in levels], dtype=float)
    var = np.array([x.var(ddof=1) for x in levels])
    var = np.maximum(var, 1e-12 * m * m + 1e-300)
    w = g / var
    a = np.stack([np.ones_like(ks), 1.0 / ks], axis=1)
    aw = a * w[:, None]
    coef = np.linalg.solve(a.T @ aw, aw.T @ m)
    return float(coef[0]), float(coef[1])


@dataclass(frozen=True)
class SelfConvergence:
    """Self-convergence of one render set (see the module docstring).

    ``ks`` (group sizes used), ``mse`` (mean MSE of the k-averages),
    ``n_groups``, ``bias2`` (``b^2`` with its interval), ``v`` (``E[MSE_1] -
    b^2``), ``verdict`` (``"consistent with 1/k"`` or ``"levels off at
    b^2"``), ``n`` renders, ``method``.
    """

    ks: np.ndarray
    mse: np.ndarray
    n_groups: np.ndarray
    bias2: Interval
    v: float
    verdict: str
    n: int
    method: str = _METHOD

    @property
    def levels_off(self) -> bool:
        """True when the ``b^2`` interval excludes 0."""
        return bool(self.bias2.low > 0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "ks": [int(k) for k in self.ks],
            "mse": [float(x) for x in self.mse],
            "n_groups": [int(g) for g in self.n_groups],
            "bias2": {"value": self.bias2.value, "low": self.bias2.low, "high": self.bias2.high, "confidence": self.bias2.confidence},
            "v": self.v,
            "verdict": self.verdict,
            "n": self.n,
            "method": self.method,
        }

    def message(self) -> str:
        """One line for ``ese check``'s messages."""
        return bias_message(self)


def bias_message(sc: SelfConvergence, *, reference_noise: float | None = None, reference_noise_how: str = "",
                 reference_noise_margin: float = 0.0) -> str:
    """The self-convergence verdict as one message line (for the CI gates).

    ``b^2`` includes the reference's own noise: ``E[(mean of k renders -
    reference)^2] = d^2 + Var(reference) + v/k``. With ``reference_noise``
    (the pixel-mean variance of the reference, e.g. ``v x spp_render /
    spp_reference`` for a reference rendered like the renders, or ``q^2 / n``
    from its std image; ``reference_noise_how`` says which) a floor whose
    interval reaches down to it (times ``1 + reference_noise_margin``: the
    reference's *realized* noise is a mean over ``P`` pixels, relative sd
    ``sqrt(2 / P)``) is reported as "the renders are as converged as the
    reference", not as bias.

    Examples
    --------
    >>> from ese_toolkit.stats import Interval
    >>> sc = SelfConvergence(np.array([1.0, 2.0, 4.0]), np.array([1.06, 0.56, 0.31]), np.array([16, 8, 4]),
    ...                      Interval(0.06, 0.05, 0.07, 0.95, "jackknife", 16), 1.0, "levels off at b^2", 16)
    >>> "as converged as the reference" in bias_message(sc, reference_noise=0.0625, reference_noise_how="v x 256/4096 spp")
    True
    """
    b = sc.bias2
    share = b.value / sc.mse[0] if sc.mse[0] > 0 else float("nan")
    verdict = sc.verdict
    tail = ""
    if reference_noise is not None and np.isfinite(reference_noise):
        how = f" ({reference_noise_how})" if reference_noise_how else ""
        if sc.levels_off and b.low <= reference_noise * (1.0 + reference_noise_margin):
            verdict = "levels off at the reference's own noise: the renders are as converged as the reference"
            tail = f"; the reference's noise accounts for {reference_noise:.3g}{how}, not a bias"
        elif sc.levels_off:
            tail = f"; the reference's noise accounts for only {reference_noise:.3g}{how}: b^2 beyond it {b.value - reference_noise:.3g}"
        else:
            tail = f"; the reference's noise is {reference_noise:.3g}{how}"
    return (
        f"self-convergence ({sc.n} renders, k = 1..{int(sc.ks[-1])}): {verdict}; "
        f"b^2 = {b.value:.3g} [{b.low:.3g}, {b.high:.3g}] ({b.confidence:.0%}), {share:.1%} of E[MSE_1]{tail}"
    )


def fit_floor(acc: SelfConvergenceAccumulator, *, confidence: float = 0.95) -> SelfConvergence:
    """``b^2`` and ``v`` of ``E[MSE_k] = b^2 + v/k`` from an accumulator, with a jackknife interval of ``b^2``.

    Raises
    ------
    InputError
        Fewer than :data:`MIN_RENDERS_SELF` renders.
    """
    from scipy import special  # stdtrit(df, q) is scipy.stats.t.ppf(q, df), without importing scipy.stats

    confidence = check_probability("confidence", confidence)
    if acc.n < MIN_RENDERS_SELF:
        raise InputError(f"self-convergence needs at least {MIN_RENDERS_SELF} renders; got {acc.n}")
    top = int(math.floor(math.log2(acc.n / 4)))
    blocks = acc.blocks(top)
    ks = 2.0 ** np.arange(top + 1)
    levels = [np.asarray(acc.group_mse[j])[blocks[j] >= 0] for j in range(top + 1)]
    blk = [b[b >= 0] for b in blocks]
    b2, v = _fit(levels, ks)
    n_blocks = len(blk[top])
    jack = np.array([_fit([x[bb != g] for x, bb in zip(levels, blk)], ks)[0] for g in range(n_blocks)])
    se = math.sqrt((n_blocks - 1) / n_blocks * float(np.sum((jack - jack.mean()) ** 2)))
    t = float(special.stdtrit(n_blocks - 1, 0.5 + confidence / 2))
    iv = Interval(b2, b2 - t * se, b2 + t * se, confidence, f"delete-one-block jackknife, {n_blocks} blocks, Student t", acc.n)
    verdict = "levels off at b^2" if iv.low > 0 else "consistent with 1/k"
    return SelfConvergence(
        ks=ks,
        mse=np.array([x.mean() for x in levels]),
        n_groups=np.array([len(x) for x in levels]),
        bias2=iv,
        v=v,
        verdict=verdict,
        n=acc.n,
    )
