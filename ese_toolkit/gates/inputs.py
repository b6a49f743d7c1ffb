"""The read stage of :func:`~ese_toolkit.gates.check`: the renders and the reference at every tile level.

One streaming pass over the renders accumulates per-pixel mean, variance and
third central moment at every tile size (:func:`.stream.pixel_moments`); the
reference is an exact image (optionally with its std image, for Welch) or
the mean of independent reference runs (their moments too).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis.kernel import scalar_image
from ..color import COLOR_MODES
from ..errors import InputError
from .pixel import PixelMoments, tile_means, tile_variance_of_mean
from .stream import pixel_moments
from .result import input_label

__all__ = ["GateRenders", "RenderPlan", "ReferenceSet", "read_renders", "plan_renders", "renders_of", "read_reference_set", "scalar_std"]


@dataclass(eq=False)
class GateRenders:
    """The renders' moments at every level (``moments``), what was skipped, and messages so far.

    Not the discovered files (that is :class:`ese_toolkit.io.RenderSet`): what the check's pass made of them.
    """

    moments: PixelMoments
    label: str
    ref_px: np.ndarray | None
    messages: list[str] = field(default_factory=list)
    reference_args: dict[str, Any] = field(default_factory=dict)  # layer/channels the reference was read with
    crop: tuple[int, int, int, int] | None = None  # the region read (analysis.crop)

    @property
    def n(self) -> int:
        return self.moments.n

    @property
    def shape(self) -> tuple[int, int]:
        return self.moments.shape


def read_renders(renders: Any, reference: Any, *, levels: Sequence[int], progress: Any, layer, channels, color,
                 reference_layer=None, reference_channels=None, find_reference: bool = True, input_transfer: str | None = None,
                 workers: int | None = None, dask: Any = None, cache_dir: Any = None, fresh: bool = False,
                 crop: tuple[int, int, int, int] | None = None) -> GateRenders:
    """Stream the renders once into moments (with skewness) at every size in ``levels``: :func:`plan_renders`, one pass, :func:`renders_of`.

    The input is listed once (:func:`ese_toolkit.analysis.read.items_and_reference`),
    the layer and channels are resolved once for the run
    (:func:`ese_toolkit.analysis.layout.resolve_layout`); the reference (given,
    or found beside the renders when ``find_reference``) is read first so the
    same pass measures the renders' self-convergence against it. A render
    that is the reference (its path or its pixels) is skipped and named; a
    set of mixed formats or spp gets one message (:func:`~ese_toolkit.analysis.layout.mixed_inputs`);
    ``input_transfer`` decodes 8-bit/sRGB files (:mod:`ese_toolkit.io.transfer`).
    The pass runs on ``workers`` local processes or ``dask``, with a chunk
    cache in ``cache_dir`` (:mod:`.stream`); the numbers do not depend on them.
    ``crop``: the region every render and the reference is read of (:mod:`ese_toolkit.analysis.crop`).
    """
    from ..analysis.stream import run_stream

    plan = plan_renders(renders, reference, levels=levels, layer=layer, channels=channels, color=color, reference_layer=reference_layer,
                        reference_channels=reference_channels, find_reference=find_reference, input_transfer=input_transfer, crop=crop)
    total, _ = run_stream("gates", plan.items, plan.state, info=plan.info, workers=workers, dask=dask, cache_dir=cache_dir, fresh=fresh,
                          progress=progress)
    return renders_of(plan, total)


@dataclass(frozen=True, eq=False)
class RenderPlan:
    """What the check's pass over the renders needs, known before it runs (:func:`plan_renders`).

    ``items`` and ``info`` (:func:`ese_toolkit.analysis.read.items_and_reference`),
    ``beside`` (the reference found beside the renders, or the one given),
    ``layout`` (:class:`~ese_toolkit.analysis.layout.Layout`), ``ref_px``
    (the reference's pixels or ``None``), ``state`` (the ``"gates"`` pass's
    settings, :func:`.stream.gate_state`), ``label``, ``crop``.
    """

    items: Sequence[Any]
    info: dict[str, Any]
    beside: Any
    layout: Any
    ref_px: np.ndarray | None
    state: dict[str, Any]
    label: str
    crop: tuple[int, int, int, int] | None = None


def plan_renders(renders: Any, reference: Any, *, levels: Sequence[int], layer, channels, color, reference_layer=None,
                 reference_channels=None, find_reference: bool = True, input_transfer: str | None = None,
                 crop: tuple[int, int, int, int] | None = None) -> RenderPlan:
    """The first half of :func:`read_renders`: the items, the layout, the reference and the ``"gates"`` pass's settings.

    The pass itself may be the check's own (:func:`read_renders`) or ride
    on an analysis of the same renders (``compare``,
    :mod:`ese_toolkit.gates.candidate`); :func:`renders_of` finishes either.
    """
    from ..analysis.layout import resolve_layout
    from ..analysis.crop import with_crop
    from ..analysis.read import items_and_reference, read_reference_image
    from .stream import gate_state

    items, found, info = items_and_reference(renders, reference if (reference is not None or find_reference) else None)
    items = with_crop(items, crop)
    beside = found
    if not find_reference:
        found = reference
    lay = resolve_layout(items, found, layer=layer, channels=channels, reference_layer=reference_layer,
                         reference_channels=reference_channels, color=color, warn=False, input_transfer=input_transfer)
    ref_px = shape0 = ref_s = digest = None
    if found is not None:
        got = read_reference_image(found, **lay.reference_args)
        lay.check_reference_size(got.pixels.shape, got.label)
        ref_px, digest = got.pixels, got.digest
        shape0 = ref_px.shape[:2]
        try:
            ref_s = scalar_image(ref_px, color)
        except ValueError:
            ref_s = None  # reported by read_reference_set
    state = gate_state(items, shape=shape0, color=color, tile=1, also_tiles=levels, skewness=True, layer=lay.layer, channels=lay.channels,
                       transfer=lay.transfer, reference=ref_s, reference_digest=digest)
    return RenderPlan(items, info, beside, lay, ref_px, state, input_label(renders), crop)


def renders_of(plan: RenderPlan, total: Any) -> GateRenders:
    """The second half of :func:`read_renders`: the merged ``"gates"`` chunk results of ``plan``'s items as a :class:`GateRenders`.

    Raises
    ------
    InputError
        Fewer than 2 usable renders.
    """
    from ..analysis.layout import mixed_inputs
    from .stream import moments_of

    pm = moments_of(total, n_items=len(plan.items), shape=plan.state["shape"], tile=1, color=plan.state["color"], skewness=True,
                    found_reference=plan.beside, info=plan.info)
    note = mixed_inputs(pm.names, pm.spp, pm.time_s)[1]
    lay = plan.layout
    return GateRenders(pm, plan.label, plan.ref_px, [f"skipped {nm}: {why}" for nm, why in pm.skipped] + ([note] if note else []),
                       {"layer": lay.reference_layer, "channels": lay.reference_channels}, plan.crop)


def scalar_std(std: np.ndarray, color: str) -> np.ndarray:
    """Std in the colour mode (:attr:`ese_toolkit.color.ColorMode.std`); luminance of RGB std is bounded above by ``sum_c w_c s_c`` (perfectly correlated channels)."""
    return COLOR_MODES[color].std(std)


@dataclass(eq=False)
class ReferenceSet:
    """The reference: an exact image (``image``, with an optional std image ``q``) or reference ``runs``."""

    chosen: str
    image: np.ndarray | None
    q: np.ndarray | None
    runs: PixelMoments | None
    n: int | None
    image_mean: np.ndarray
    image_var: np.ndarray | None

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Reference mean, (for Welch) variance of its mean, and (runs) skewness at tile size ``k``."""
        if self.runs is not None:
            m, v, g = self.runs.at_tile(k)
            return m, (v if self.chosen == "welch" else None), (g if self.chosen == "welch" else None)
        rv = tile_variance_of_mean(self.q * self.q, k) if (self.q is not None and self.chosen == "welch") else None
        return tile_means(self.image, k), rv, None

    @property
    def max_value(self) -> float:
        """The largest reference value (for the constant-region bound)."""
        if self.runs is not None:
            return float(self.runs.max_value)
        return float(np.max(self.image)) if self.image.size else 0.0


def read_reference_set(s: GateRenders, reference, reference_std, reference_n, reference_runs, chosen, *, levels, layer, channels, color) -> ReferenceSet:
    """Read the reference (image, std image or runs) and check it matches the renders."""
    from ..analysis.read import read_reference

    if reference_runs is not None:
        rm = pixel_moments(reference_runs, shape=s.shape, color=color, tile=1, also_tiles=levels, skewness=True, layer=layer, channels=channels)
        s.messages.extend(f"skipped reference run {nm}: {why}" for nm, why in rm.skipped)
        ivar = rm.image_means.var(axis=0, ddof=1) if chosen == "welch" else None
        return ReferenceSet(chosen, None, None, rm, rm.n, rm.image_means.mean(axis=0), ivar)
    reference = s.moments.found_reference if reference is None else reference
    if reference is None:
        raise InputError("no reference: give one (or reference_runs); none was found beside the renders")
    ref_px = s.ref_px if s.ref_px is not None else read_reference(reference, layer=layer, channels=channels)[0]
    shape, nch = s.shape, s.moments.mean.shape[2]
    if ref_px.shape[:2] != tuple(shape):
        raise InputError(f"the reference is {ref_px.shape[1]}x{ref_px.shape[0]} but the renders are {shape[1]}x{shape[0]} (width x height)")
    try:
        ref_s = scalar_image(ref_px, color)
    except ValueError as exc:
        raise InputError(f"unusable reference: {exc}") from None
    if ref_s.shape[2] != nch:
        raise InputError(f"the reference has {ref_px.shape[2]} channels, the renders {nch} in {color} mode")
    q = ivar = None
    if reference_std is not None:
        q = scalar_std(_read_std(reference_std, layer=layer, channels=channels), color)
        if q.shape[:2] != tuple(shape) or q.shape[2] != nch:
            raise InputError(f"the reference std image is {q.shape[1]}x{q.shape[0]}x{q.shape[2]}; expected {shape[1]}x{shape[0]}x{nch}")
        if chosen == "welch":
            ivar = (q * q).sum(axis=(0, 1)) / float(q.shape[0] * q.shape[1]) ** 2
        else:
            s.messages.append("test='t': the reference's std was given but is ignored (the reference is taken as exact)")
    return ReferenceSet(chosen, ref_s, q, None, reference_n if reference_std is not None else None, ref_s.mean(axis=(0, 1)), ivar)


def _read_std(reference_std: Any, *, layer, channels) -> np.ndarray:
    from ..analysis.read import read_reference

    try:
        px, _ = read_reference(reference_std, layer=layer, channels=channels)
    except InputError as exc:
        raise InputError(str(exc).replace("reference", "reference std", 1)) from None
    if np.any(px < 0):
        raise InputError("the reference std image holds negative values")
    return px
