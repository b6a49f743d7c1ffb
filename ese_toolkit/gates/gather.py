"""The gather stage of the bias gate: the renders and the reference read once, into what every test needs (:class:`CheckInputs`).

:func:`gather_check` validates the read options, streams the renders once
into moments at every tile level (:mod:`.inputs`), reads the reference (an
image, with its std image, or reference runs), its storage and spp
(:mod:`.precision`), and the read pass' diagnostics: independence of the
renders (an inconclusive reason when violated), whether they are all one
image, the self-convergence message. :func:`~ese_toolkit.gates.check.run_check`
then tests at any alpha without reading again (a staged test, as in Mitsuba
3's ``chi2.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import numpy as np

from .._validate import check_choice, check_positive_int
from ..color import COLOR_MODES
from ..errors import InputError
from .identical import all_identical
from .inputs import GateRenders, ReferenceSet, read_reference_set, read_renders
from .pixel import TESTS
from .precision import ReferenceInfo, reference_info

__all__ = ["AUTO_LEVELS", "CheckInputs", "gather_check", "check_read_options"]

#: Tile sizes ``tile="auto"`` tests, each at a Bonferroni share of alpha (sizes with fewer than 2x2 tiles are dropped).
AUTO_LEVELS = (1, 2, 4, 8, 16, 32, 64)


@dataclass(frozen=True, eq=False)
class CheckInputs:
    """What the bias gate's tests need, gathered once (:func:`gather_check`).

    ``renders``/``reference``: the renders' moments at every level in
    ``levels`` and the reference; ``test``: the t-test chosen (``"t"`` or
    ``"welch"``); ``info``: the reference's storage, spp and digest;
    ``reference_spp``: the spp given (``None``: ``info``'s, see :attr:`spp`);
    ``blocking``: inconclusive reasons found while reading (renders not
    independent); ``identical``: all renders are one image; ``inputs``: what
    was tested, for ``verdict.json``; ``messages``: the notes so far.
    """

    renders: GateRenders
    reference: ReferenceSet
    levels: tuple[int, ...]
    test: str
    info: ReferenceInfo
    reference_spp: float | None
    blocking: tuple[str, ...]
    identical: bool
    inputs: dict[str, Any] = field(default_factory=dict)
    messages: tuple[str, ...] = ()

    @property
    def spp(self) -> float | None:
        """The reference's spp: given, else from its sidecar or header (``None``: unknown)."""
        return self.reference_spp if self.reference_spp is not None else self.info.spp


def gather_check(
    renders: Any,
    reference: Any = None,
    *,
    test: str = "auto",
    tile: int | str | None = "auto",
    reference_std: Any = None,
    reference_n: int | None = None,
    reference_runs: Any = None,
    reference_spp: float | None = None,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    reference_layer: str | None = None,
    reference_channels: Sequence[str] | None = None,
    color: str = "luminance",
    progress: Any = False,
    input_transfer: str | None = None,
    workers: int | None = None,
    dask: Any = None,
    cache_dir: str | PathLike | None = None,
    fresh: bool = False,
    crop: Sequence[int] | None = None,
) -> CheckInputs:
    """Read the renders (once) and the reference into the bias gate's :class:`CheckInputs`.

    The parameters are :func:`~ese_toolkit.gates.check`'s read options:
    ``renders`` a folder, glob, list of paths or arrays, or a
    :class:`~.inputs.GateRenders` already read; ``reference`` an image
    (``None``: the mean of ``reference_runs``, else ``reference.exr`` beside
    the renders); ``test`` ``"auto"``/``"t"``/``"welch"``; ``tile`` the levels
    (``"auto"``: :data:`AUTO_LEVELS`); ``reference_std`` with ``reference_n``,
    or ``reference_runs``: the reference's variance (Welch); ``reference_spp``;
    what to read (``layer``, ``channels``, ``reference_layer``,
    ``reference_channels``, ``color``, ``input_transfer``, ``crop``); how
    (``progress``, ``workers``, ``dask``, ``cache_dir``, ``fresh``). The
    numbers do not depend on how.

    Raises
    ------
    InputError
        Bad options, no reference, mismatched sizes, fewer than 2 usable renders.
    """
    check_choice("color", color, COLOR_MODES)
    if reference_spp is not None and not (np.isfinite(reference_spp) and reference_spp >= 1):
        raise InputError(f"reference_spp must be a number of samples >= 1; got {reference_spp!r}")
    levels, chosen, reference_n = check_read_options(tile, test, reference, reference_std, reference_n, reference_runs)
    opts = {"layer": layer, "channels": tuple(channels) if channels is not None else None, "color": color}
    crop = _region(crop, reference_std, reference_runs)
    if isinstance(renders, GateRenders):
        s = renders
    else:
        s = read_renders(renders, reference, levels=levels, progress=progress, find_reference=reference_runs is None,
                         reference_layer=reference_layer, reference_channels=reference_channels, input_transfer=input_transfer,
                         workers=workers, dask=dask, cache_dir=cache_dir if crop is None else None, fresh=fresh, crop=crop,
                         **opts)
    r = read_reference_set(s, reference, reference_std, reference_n, reference_runs, chosen, levels=levels, **opts)
    runs = reference_runs is not None
    ref_used = reference_runs if runs else (s.moments.found_reference if reference is None else reference)
    info = reference_info(ref_used, runs=runs, **(s.reference_args or {"layer": layer, "channels": opts["channels"]}))
    blocking, identical = _diagnostics(s, r, reference_spp if reference_spp is not None else info.spp)
    return CheckInputs(s, r, tuple(levels), chosen, info, reference_spp, tuple(blocking), identical,
                       _inputs(renders, ref_used, s, runs), tuple(s.messages))


def check_read_options(tile, test, reference, reference_std, reference_n, reference_runs) -> tuple[tuple[int, ...], str, int | None]:
    """Validate the tile and test options; return ``(levels, chosen test, reference_n)``.

    Examples
    --------
    >>> check_read_options("auto", "auto", None, None, None, None)
    ((1, 2, 4, 8, 16, 32, 64), 't', None)
    """
    check_choice("test", test, TESTS)
    if isinstance(tile, str) and tile != "auto":
        raise InputError(f"tile must be a positive integer, 'auto' or None; got {tile!r}")
    levels = AUTO_LEVELS if tile == "auto" else (1,) if tile is None else (check_positive_int("tile", tile),)
    if reference_n is not None:
        reference_n = check_positive_int("reference_n", reference_n, minimum=2)
    if reference_std is not None and reference_runs is not None:
        raise InputError("give the reference's variance either as reference_std or as reference_runs, not both")
    if reference_runs is not None and reference is not None:
        raise InputError("with reference_runs the reference is the runs' mean; do not give a reference image too")
    if reference_std is not None and reference_n is None:
        raise InputError("reference_std needs reference_n, the number of samples the reference averages")
    if reference_n is not None and reference_std is None:
        raise InputError("reference_n only applies with reference_std")
    has_var = reference_std is not None or reference_runs is not None
    if test == "welch" and not has_var:
        raise InputError("test='welch' needs the reference's variance: reference_std with reference_n, or reference_runs")
    chosen = ("welch" if has_var else "t") if test == "auto" else test
    return tuple(levels), chosen, reference_n


def _diagnostics(s: GateRenders, r: ReferenceSet, ref_spp: float | None) -> tuple[list[str], bool]:
    """Independence (an inconclusive reason when violated), whether all renders are identical, and the
    self-convergence message (with the reference's own noise when it is known) from the read pass."""
    from ..independence import independence
    from ..rates import bias_message

    pm = s.moments
    ind = independence(pm.digests, pm.pair_index, pm.pair_sq_diff, float(np.sum(pm.variance)), files=pm.names)
    v, rv = float(np.mean(pm.at_tile(1)[1])), r.at(1)[1]  # the renders' mean pixel variance; the reference's own (Welch), or None
    noise, how = _reference_noise(s, r, ref_spp, v, rv)
    if pm.self_convergence is not None:
        margin = 2.0 * np.sqrt(2.0 / max(pm.mean.size, 1))  # two sd of the realized mean square over the pixels
        s.messages.append(bias_message(pm.self_convergence, reference_noise=noise, reference_noise_how=how, reference_noise_margin=margin))
    if noise is not None and rv is None and v > 0 and noise > 0.1 * v / pm.n:
        s.messages.append(
            f"the reference's own noise ({how}) is {noise / (v / pm.n):.2g}x the variance of the renders' mean, but the one-sample "
            "t-test takes the reference as exact: give its variance (reference_std with reference_n, or reference_runs) for Welch's test"
        )
    return ([] if ind.independent else [ind.message]), all_identical(pm.digests)


def _reference_noise(s: GateRenders, r: ReferenceSet, ref_spp: float | None, v: float, rv: np.ndarray | None) -> tuple[float | None, str]:
    """The reference's pixel-mean variance: from its own variance ``rv`` when given, else ``v x spp_render / spp_reference``
    (``v``: the renders' mean pixel variance)."""
    if rv is not None and r.n:
        return float(np.mean(rv)) / r.n, f"its variance over {r.n} samples or runs"
    spp = s.moments.spp
    spp = spp[np.isfinite(spp)]
    if ref_spp is None or not spp.size:
        return None, ""
    sr = float(np.median(spp))
    return v * sr / ref_spp, f"a render's variance x {sr:g}/{ref_spp:g} spp"


def _region(crop: Any, reference_std: Any, reference_runs: Any) -> tuple[int, int, int, int] | None:
    """The checked crop; refused with a std image or reference runs (they are not read cropped)."""
    from ..analysis.crop import check_crop

    crop = check_crop(crop)
    if crop is not None and (reference_std is not None or reference_runs is not None):
        raise InputError("crop works with a reference image only, not with reference_std or reference_runs")
    return crop


def _inputs(renders: Any, reference: Any, s: GateRenders, runs: bool) -> dict[str, Any]:
    """What was tested, for verdict.json: the renders (source, names read) and the reference."""
    from ..io.discovery import is_pathlike

    src = s.moments.source.get("input") or (str(renders) if is_pathlike(renders) else "arrays")
    ref = str(reference) if is_pathlike(reference) else ("arrays" if reference is not None else None)
    return {"renders": str(src), "render_files": list(s.moments.names), "reference": ref, "reference_kind": "runs" if runs else "image",
            "crop": list(s.crop) if s.crop is not None else None}
