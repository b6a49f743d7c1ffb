r"""Are the renders independent? Duplicate renders and the pooled pair correlation of their errors.

The proxy algorithm's interval assumes independent renders. A seed left
fixed, an animated seed turned off, or a renderer that ignores its seed
(LuxCore's TILEPATHCPU) gives renders that are identical or correlated, and
an interval computed from them is confidently wrong (zero width for
identical renders). Two checks, both from numbers the analysis streams:

- **Duplicates**: renders whose decoded pixels hash to the same digest
  (:func:`pixel_digest`), grouped with their file names.
- **Pair correlation**: for pairs of renders ``(a, b)`` with errors
  ``e = render - reference``,

  .. math::

      r_{ab} = 1 - \frac{D_{ab}}{2 V}, \qquad
      D_{ab} = \sum_{\text{pixels}} (e_a - e_b)^2, \qquad
      V = \sum_{\text{pixels}} s^2(e),

  where :math:`s^2(e)` is the per-pixel sample variance (N-1) of the error
  over all renders. For identically distributed renders
  :math:`E[D_{ab}] = 2 \sum \sigma^2 (1 - \rho_{ab})`, so :math:`r_{ab}` estimates
  the correlation :math:`\rho_{ab}` of the pair's errors (pooled over pixels):
  about 0 for independent renders, 1 for identical ones. It is immune to a
  biased reference (the reference cancels in :math:`e_a - e_b`). The pooled
  estimate is :math:`\bar r`, the mean over the pairs, with its standard
  error over pairs (lag-1 covariance included: consecutive pairs share a
  render).

  Overlapping pairs share renders, and a firefly in one render moves both
  its pairs' terms, which makes this standard error conservative on
  heavy-tailed renders (measured in the calibration).

  A correlation shared equally by *all* renders cannot be told from
  bias (it is absorbed in :math:`V`); what is caught is renders that are
  more alike than the rest, e.g. neighbours that repeat a seed.

The verdict (:data:`RULE`): not independent when there is a duplicate group,
or when :math:`\bar r > \rho_{min}` and :math:`\bar r / \mathrm{se} > z`. Its
false-warning rate on seeded independent sets is measured by
``benchmarks/calibrate_independence.py`` and recorded in ``docs/inputs.md``.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019 (the proxy algorithm's
   independent short renders).
.. [2] W. K. Newey, K. D. West. A simple, positive semi-definite,
   heteroskedasticity and autocorrelation consistent covariance matrix.
   Econometrica 55(3), 1987 (the lag-1 standard error).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

try:  # xxh3 hashes at memory speed; BLAKE2b is the standard-library fallback
    import xxhash as _xxhash
except ImportError:  # pragma: no cover - xxhash is a dependency
    _xxhash = None

#: How :func:`pixel_digest` hashes (named in the outputs).
DIGEST_METHOD = "xxh3_128" if _xxhash is not None else "blake2b-128"

__all__ = [
    "Independence",
    "IndependenceWarning",
    "RULE",
    "pixel_digest",
    "DIGEST_METHOD",
    "pair_sq_diffs",
    "independence",
    "independence_from_analysis",
    "mark_interval",
    "apply_independence",
    "INCONCLUSIVE",
]

#: What ``check`` and ``compare`` say when the renders are not independent.
INCONCLUSIVE = "inconclusive: renders are not independent (same seed?)"

#: The warning rule: ``rho_min`` (smallest correlation worth a warning) and
#: ``z`` (one-sided standard errors above 0). See docs/inputs.md for its
#: measured false-warning rate and power.
RULE: dict[str, float] = {"rho_min": 0.05, "z": 4.0}


class IndependenceWarning(UserWarning):
    """The renders are not independent; the message names the duplicate groups."""


def pixel_digest(px: np.ndarray | Sequence[np.ndarray]) -> str:
    """A 128-bit hex digest of the decoded pixels, channel by channel (with their dtype and shape).

    ``px`` is an ``H x W (x C)`` array or the ``C`` planes of one (as OpenEXR
    decodes them); both forms of the same pixels give the same digest. Two
    renders with the same digest decoded to the same pixels: a render copied
    under two names, or a renderer run twice with the same seed.

    Examples
    --------
    >>> a = np.zeros((4, 4, 3), np.float32)
    >>> pixel_digest(a) == pixel_digest(a.copy()) != pixel_digest(a + 1)
    True
    >>> pixel_digest(a) == pixel_digest(tuple(a[:, :, c].copy() for c in range(3)))
    True
    """
    if isinstance(px, np.ndarray):
        a = px if px.ndim == 3 else px.reshape(px.shape[0], -1, 1)
        planes = [np.ascontiguousarray(a[:, :, c]) for c in range(a.shape[2])]
    else:
        planes = [np.ascontiguousarray(p) for p in px]
    head = f"{planes[0].dtype.str}{planes[0].shape + (len(planes),)}".encode()
    h = _xxhash.xxh3_128(head) if _xxhash is not None else hashlib.blake2b(head, digest_size=16)
    for p in planes:
        h.update(memoryview(p).cast("B"))
    return h.hexdigest()


def pair_sq_diffs(errors: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``D_ab = sum over pixels and channels of (e_a - e_b)^2`` for each row ``(a, b)`` of ``pairs`` (float64).

    A reference implementation for small in-memory sets (the analysis streams
    these over consecutive renders of a chunk).
    """
    e = np.asarray(errors, dtype=np.float64).reshape(len(errors), -1)
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return np.array([float(np.sum((e[a] - e[b]) ** 2)) for a, b in p])


@dataclass(frozen=True)
class Independence:
    """The result of :func:`independence`.

    Attributes
    ----------
    n
        Renders checked.
    duplicates
        Groups (two or more) of file names whose pixels are bit-identical.
    rho
        Pooled pair correlation of the errors, ``mean_ab (1 - D_ab / (2 V))``
        (NaN without pairs; 1 when every pair is identical).
    rho_se
        Its standard error over pairs (lag-1 covariance of overlapping pairs included).
    n_pairs
        Pairs the correlation was estimated on.
    independent
        The verdict: no duplicates, and no correlation by :data:`RULE`.
    message
        One line: what was found (naming the duplicate groups), or that nothing was.
    method
        The estimator and rule, for the outputs.
    """

    n: int
    duplicates: tuple[tuple[str, ...], ...]
    rho: float
    rho_se: float
    n_pairs: int
    independent: bool
    message: str
    method: str

    @property
    def n_duplicates(self) -> int:
        """Renders that repeat another one (group sizes minus one)."""
        return sum(len(g) - 1 for g in self.duplicates)

    def to_dict(self) -> dict[str, Any]:
        """The content of ``summary.json["independence"]``."""
        f = lambda x: None if not math.isfinite(x) else float(x)  # noqa: E731
        return {
            "independent": self.independent,
            "n": self.n,
            "duplicate_groups": [list(g) for g in self.duplicates],
            "n_duplicates": self.n_duplicates,
            "rho": f(self.rho),
            "rho_se": f(self.rho_se),
            "n_pairs": self.n_pairs,
            "rule": dict(RULE),
            "method": self.method,
            "message": self.message,
        }


def _groups(digests: Sequence[str], files: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    by: dict[str, list[str]] = {}
    for d, f in zip(digests, files):
        by.setdefault(d, []).append(f)
    return tuple(tuple(g) for g in by.values() if len(g) > 1)


def _pooled(r: np.ndarray, pairs: np.ndarray) -> tuple[float, float]:
    """Mean of ``r`` and its standard error with the covariance of pairs that share a render."""
    p = len(r)
    if p == 0:
        return math.nan, math.nan
    m = float(r.mean())
    if p < 2:
        return m, math.nan
    d = r - m
    var = float(d @ d) / (p - 1)
    # Pairs sharing a render (consecutive pairs (i, i+1), (i+1, i+2)) are positively correlated.
    share = (pairs[1:, 0] == pairs[:-1, 1]) | (pairs[1:, 0] == pairs[:-1, 0]) | (pairs[1:, 1] == pairs[:-1, 1])
    cov = float(np.sum(d[1:] * d[:-1] * share)) / (p - 1)
    return m, math.sqrt(max(var + 2.0 * cov, var / 4.0) / p)


def independence(
    digests: Sequence[str],
    pair_index: Any,
    pair_sq_diff: Any,
    error_variance_sum: float,
    *,
    files: Sequence[str] | None = None,
) -> Independence:
    """Check that renders are independent: duplicate digests and the pooled pair correlation.

    Parameters
    ----------
    digests
        :func:`pixel_digest` of each used render's decoded pixels, input order.
    pair_index
        ``P x 2`` positions (into ``digests``/``files``) of the pairs measured.
    pair_sq_diff
        ``P`` values ``D_ab = sum over pixels/channels of (e_a - e_b)^2``, raw units.
    error_variance_sum
        ``V``: the sum over pixels (and channels) of the per-pixel sample
        variance (N-1) of the error, in the same units.
    files
        Names of the renders (default: ``render_<i>``).

    Returns
    -------
    Independence

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> e = rng.normal(size=(30, 16, 16))
    >>> pairs = np.array([(i, i + 1) for i in range(29)])
    >>> v = float(e.var(axis=0, ddof=1).sum())
    >>> res = independence([pixel_digest(x) for x in e], pairs, pair_sq_diffs(e, pairs), v)
    >>> res.independent, abs(res.rho) < 0.05
    (True, True)
    >>> same = np.repeat(e[:1], 30, axis=0)
    >>> dup = independence([pixel_digest(x) for x in same], pairs, pair_sq_diffs(same, pairs), 0.0)
    >>> dup.independent, dup.rho, dup.n_duplicates
    (False, 1.0, 29)
    """
    digests = list(digests)
    n = len(digests)
    names = list(files) if files is not None else [f"render_{i}" for i in range(n)]
    if len(names) != n:
        raise ValueError(f"files must name each of the {n} digests; got {len(names)}")
    pairs = np.asarray(pair_index, dtype=np.int64).reshape(-1, 2)
    d = np.asarray(pair_sq_diff, dtype=np.float64).reshape(-1)
    if len(d) != len(pairs):
        raise ValueError(f"pair_sq_diff must have one value per pair ({len(pairs)}); got {len(d)}")
    v = float(error_variance_sum)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"error_variance_sum must be a finite non-negative number; got {error_variance_sum!r}")
    ok = np.isfinite(d)
    pairs, d = pairs[ok], d[ok]
    dups = _groups(digests, names)
    rho, se = _estimate(d, v, pairs)
    correlated = math.isfinite(rho) and rho > RULE["rho_min"] and (se == 0 or (math.isfinite(se) and rho / se > RULE["z"]))
    method = (
        "duplicates: identical digests of the decoded pixels; rho = mean over pairs of 1 - D_ab / (2 V), "
        "D_ab = sum (e_a - e_b)^2, V = sum of per-pixel sample variances (N-1) of e; "
        f"se over pairs with lag-1 covariance; not independent if duplicates, or rho > {RULE['rho_min']:g} with rho/se > {RULE['z']:g}"
    )
    return Independence(
        n=n,
        duplicates=dups,
        rho=float(rho),
        rho_se=float(se),
        n_pairs=int(len(d)),
        independent=not dups and not correlated,
        message=_message(n, dups, rho, se, len(d), correlated),
        method=method,
    )


def _estimate(d: np.ndarray, v: float, pairs: np.ndarray) -> tuple[float, float]:
    """Pooled ``mean(1 - D / (2V))`` and its standard error over pairs."""
    if not len(d):
        return math.nan, math.nan
    if v == 0 or v <= 1e-12 * float(np.mean(d)):  # no variance: identical renders, or a deterministic pass
        return (1.0, 0.0) if np.all(d == 0) else (math.nan, math.nan)
    return _pooled(1.0 - d / (2.0 * v), pairs)


def _message(n: int, dups: tuple[tuple[str, ...], ...], rho: float, se: float, n_pairs: int, correlated: bool) -> str:
    corr = f"pair correlation of the errors {rho:.3g} +- {se:.2g} over {n_pairs} pairs" if math.isfinite(rho) else "no pair correlation (too few pairs)"
    if dups:
        shown = "; ".join(_short(g) for g in dups[:3]) + (f"; and {len(dups) - 3} more groups" if len(dups) > 3 else "")
        k = sum(len(g) - 1 for g in dups)
        return f"renders are not independent (same seed?): {k} of {n} repeat another bit for bit ({shown}); {corr}"
    if correlated:
        return f"renders are not independent (same seed?): {corr}"
    return f"renders look independent: no duplicates among {n}, {corr}"


def _short(group: Sequence[str]) -> str:
    g = list(group)
    return " = ".join(g) if len(g) <= 3 else f"{g[0]} = {g[1]} = ... = {g[-1]} ({len(g)} files)"


def independence_from_analysis(analysis: Any) -> Independence:
    """:func:`independence` from an :class:`~ese_toolkit.analysis.Analysis` that carries ``digests``,
    ``pair_index``, ``pair_sq_diff`` and ``error_variance_sum``.

    Raises
    ------
    ValueError
        When the analysis does not carry them (an older saved analysis).
    """
    need = ("digests", "pair_index", "pair_sq_diff", "error_variance_sum")
    missing = [k for k in need if getattr(analysis, k, None) is None]
    if missing:
        raise ValueError(f"this analysis does not carry {', '.join(missing)} (analysed by an older version?)")
    return independence(analysis.digests, analysis.pair_index, analysis.pair_sq_diff, analysis.error_variance_sum, files=analysis.files)


def mark_interval(interval: Any, result: Independence) -> Any:
    """The E[MSE] interval, marked unreliable (with the reason in its note) when the renders are not independent.

    Examples
    --------
    >>> from ese_toolkit.stats import Interval
    >>> iv = Interval(1.0, 1.0, 1.0, 0.95, "bootstrap-t", 30)
    >>> bad = Independence(30, (("a", "b"),), 1.0, 0.0, 29, False, "renders are not independent", "")
    >>> mark_interval(iv, bad).reliable, mark_interval(iv, bad).note
    (False, 'renders are not independent')
    """
    if result.independent:
        return interval
    note = result.message if not interval.note else f"{interval.note}; {result.message}"
    return dataclasses.replace(interval, reliable=False, note=note)


def apply_independence(analysis: Any, *, warn: bool = True) -> Independence | None:
    """Check an analysis's renders, record the result and act on it; the one call ``analyze`` makes.

    Stores :meth:`Independence.to_dict` in ``analysis.options["independence"]``
    (``summary.json["independence"]``), marks ``analysis.expected_mse``
    unreliable when the renders are not independent (:func:`mark_interval`),
    and, with ``warn``, emits one :class:`IndependenceWarning` naming the
    groups. Returns ``None`` (and changes nothing) for an analysis that does
    not carry the streamed data (an older saved one).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from ese_toolkit.stats import Interval
    >>> a = SimpleNamespace(digests=["x", "x"], pair_index=[[0, 1]], pair_sq_diff=[0.0], error_variance_sum=0.0,
    ...                     files=["a.exr", "b.exr"], options={}, expected_mse=Interval(1.0, 1.0, 1.0, 0.95, "normal", 2))
    >>> apply_independence(a, warn=False).independent, a.expected_mse.reliable, a.options["independence"]["duplicate_groups"]
    (False, False, [['a.exr', 'b.exr']])
    """
    import warnings

    try:
        result = independence_from_analysis(analysis)
    except ValueError:
        return None
    analysis.options["independence"] = result.to_dict()
    analysis.expected_mse = mark_interval(analysis.expected_mse, result)
    if warn and not result.independent:
        warnings.warn(result.message, IndependenceWarning, stacklevel=2)
    return result
