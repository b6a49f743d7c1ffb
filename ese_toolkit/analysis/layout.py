"""The layout of a run: which layer and channels are read from every render and from the reference.

Resolved once, before any render is analysed, by :func:`resolve_layout`
(called by :func:`ese_toolkit.analysis.analyze` and the gates' reader path),
then passed explicitly to every read, so a render that differs is skipped
with its reason instead of deciding the layout for the others. The rules are
in ``docs/inputs.md``.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..color import COLOR_MODES
from ..errors import InputError, ReadError
from ..spec import ReadSpec, read_spec
from .crop import cropped_size
from .read import Item, first_reasons

__all__ = ["Layout", "LayoutWarning", "resolve_layout", "mixed_inputs", "STORAGE_SAMPLE"]


class LayoutWarning(UserWarning):
    """Something about how the renders are stored that affects the numbers (lossy compression, unparseable metadata)."""


_RGB = ("R", "G", "B")


@dataclass(frozen=True)
class Layout:
    """The layer and channels every file of a run is read with, resolved once by :func:`resolve_layout`.

    Attributes
    ----------
    layer, channels
        What is read from every render (``layer`` is a key of
        :func:`ese_toolkit.io.read_layers`, ``""`` the unprefixed layer);
        ``None`` for array input.
    n_channels
        Channels per render; a render with another count is skipped.
    reference_layer, reference_channels
        What is read from the reference (``None``: no file reference).
    color
        The colour mode the layout was checked for.
    resolved_from
        The file the renders' layout was taken from.
    compression
        ``((compression, number of renders), ...)`` over the render files'
        headers (all, or :data:`STORAGE_SAMPLE` evenly spaced, the sample's
        counts then scaled to every render: exact for a set stored one way).
    pixel_type
        How the first render stores its channels (``half``, ``float``).
    lossy
        Renders stored with a compression that loses information for their pixel type.
    default_name
        A label from the renderer's metadata, else ``parent/child`` of the renders' folder.
    transfer
        How non-linear (8-bit, sRGB) files are decoded, a key of
        :data:`ese_toolkit.io.transfer.INPUT_TRANSFERS`; ``None``: they are refused.
    render_size
        ``(height, width)`` of the renders when the first and last agree, else ``None``.
    formats
        ``((file ending, number of renders), ...)``.
    crop
        ``(x, y, w, h)``: the region every render and the reference is read
        of (:mod:`~ese_toolkit.analysis.crop`), ``None`` for the whole image.
    """

    layer: str | None = None
    channels: tuple[str, ...] | None = None
    n_channels: int | None = None
    reference_layer: str | None = None
    reference_channels: tuple[str, ...] | None = None
    color: str = "luminance"
    resolved_from: str = ""
    compression: tuple[tuple[str, int], ...] = ()
    pixel_type: str = ""
    lossy: int = 0
    default_name: str | None = None
    transfer: str | None = None
    render_size: tuple[int, int] | None = None
    formats: tuple[tuple[str, int], ...] = ()
    notes: tuple[str, ...] = field(default=(), compare=False)
    crop: tuple[int, int, int, int] | None = None

    @property
    def render_args(self) -> dict[str, Any]:
        """``layer=``, ``channels=`` and ``transfer=`` for :func:`load_item`."""
        return {"layer": self.layer, "channels": self.channels, "transfer": self.transfer}

    @property
    def reference_args(self) -> dict[str, Any]:
        """``layer=``, ``channels=``, ``transfer=`` and ``crop=`` for :func:`read_reference_image`."""
        return {"layer": self.reference_layer, "channels": self.reference_channels, "transfer": self.transfer, "crop": self.crop}

    def check_reference_size(self, shape: tuple[int, ...], label: str) -> None:
        """``InputError`` naming the reference when its ``(height, width)`` is not the renders' (:attr:`render_size`).

        Examples
        --------
        >>> Layout(render_size=(128, 128)).check_reference_size((64, 64), "ref.exr")
        Traceback (most recent call last):
        ...
        ese_toolkit.errors.InputError: reference ref.exr is 64x64 but the renders are 128x128 (width x height)
        """
        h, w = int(shape[0]), int(shape[1])
        if self.render_size is not None and (h, w) != tuple(self.render_size):
            rh, rw = self.render_size
            raise InputError(f"reference {label} is {w}x{h} but the renders are {rw}x{rh} (width x height)")

    @property
    def quantity(self) -> str:
        """What the error is computed on: ``luminance`` (of R,G,B only), a channel name, or the channel names.

        Examples
        --------
        >>> Layout(channels=("R", "G", "B")).quantity, Layout(channels=("R",)).quantity
        ('luminance', 'R')
        >>> Layout(channels=("X", "Y", "Z"), color="rgb").quantity
        'X,Y,Z'
        """
        ch, n = self.channels, self.n_channels
        if self.color == "luminance":
            if ch is None:
                return "luminance" if n in (None, 3) else "the single channel"
            return "luminance" if ch == _RGB else ",".join(ch)
        if ch is None:
            return "RGB" if n in (None, 3) else f"{n} channels"
        return ",".join(ch)

    def to_dict(self) -> dict[str, Any]:
        """Provenance: the layers, channels, quantity and storage of the run."""
        return {
            "layer": self.layer,
            "channels": list(self.channels) if self.channels is not None else None,
            "reference_layer": self.reference_layer,
            "reference_channels": list(self.reference_channels) if self.reference_channels is not None else None,
            "quantity": self.quantity,
            "layout_from": self.resolved_from or None,
            "compression": dict(self.compression) or None,
            "pixel_type": self.pixel_type or None,
            "lossy_storage": self.lossy,
            "default_name": self.default_name,
            "input_transfer": self.transfer,
            "formats": dict(self.formats) or None,
            "crop": list(self.crop) if self.crop is not None else None,
        }


def _for_color(channels: tuple[str, ...], color: str, what: str) -> tuple[str, ...]:
    """Check (and order) channels for the colour mode: luminance is of R,G,B only, or of one channel."""
    if color != "luminance" or len(channels) == 1:
        return channels
    if set(channels) == set(_RGB) and len(channels) == 3:
        return _RGB
    raise InputError(
        f"luminance is computed from R,G,B (or one channel); the {what} channels are {','.join(channels)}: "
        "pass --color rgb to use every channel, or choose R,G,B or one channel with --channels"
    )


def _select(groups: dict[str, list[str]], layer: str | None, channels: Sequence[str] | None, what: str) -> tuple[str, tuple[str, ...]]:
    from ..io.image import select_group

    return select_group(groups, layer=layer, channels=channels, what=what)


def _only_rgb(groups: dict[str, list[str]], what: str, why: str) -> tuple[str, tuple[str, ...]]:
    """The reference's fallback: its unprefixed R,G,B, else its only layer with R,G,B."""
    if "" in groups and set(_RGB) <= set(groups[""]):
        return "", _RGB
    rgb = [g for g, names in groups.items() if set(_RGB) <= set(names)]
    if len(rgb) == 1:
        return rgb[0], _RGB
    raise InputError(f"unusable reference {what}: {why}; choose with --reference-layer/--reference-channels")


def _reference_layout(reference: Any, *, layer, channels, reference_layer, reference_channels) -> tuple[str | None, tuple[str, ...] | None, int | None, bool]:
    """(layer, channels, channel count, chosen by default) of the reference."""
    from ..io import read_layers
    from ..io.discovery import is_pathlike

    if reference is None:
        return None, None, None, False
    if not is_pathlike(reference):
        a = np.asarray(reference)
        return None, None, (1 if a.ndim == 2 else int(a.shape[-1]) if a.ndim == 3 else None), False
    p = Path(str(reference))
    try:
        groups, _ = read_layers(p)
        if reference_layer is not None or reference_channels is not None:
            key, ch = _select(groups, reference_layer, reference_channels, str(p))
            return key, ch, len(ch), False
        if layer is not None or channels is not None:
            try:
                key, ch = _select(groups, layer, channels, str(p))
            except ReadError as exc:
                key, ch = _only_rgb(groups, str(p), str(exc).replace(f"{p}: ", ""))
            return key, ch, len(ch), False
        key, ch = _select(groups, None, None, str(p))
        return key, ch, len(ch), True
    except ReadError as exc:
        raise InputError(f"unusable reference {p}: {str(exc).replace(f'{p}: ', '')}") from None


def _render_layout(items: Sequence[Item], *, layer, channels, follow: tuple[str, ...] | None) -> tuple[Item, str, tuple[str, ...]]:
    """The first render whose layers give a layout, and that layout.

    ``follow``: the reference's channels, which the renders take when the
    caller chose none (a render without them does not set the layout).
    """
    from ..io import read_layers

    reasons: dict[int, tuple[str, str]] = {}
    for it in items:
        if it.skip is not None:  # the reference, by its path
            continue
        try:
            groups, _ = read_layers(it.path)
            if layer is not None or channels is not None or follow is None:
                key, ch = _select(groups, layer, channels, it.name)
            else:
                try:
                    key, ch = _select(groups, None, None, it.name)
                except ReadError:
                    key, ch = "", ()
                if set(ch) != set(follow) or len(ch) != len(follow):
                    key, ch = _select(groups, None, follow, it.name)
        except ReadError as exc:
            reasons[it.index] = (it.name, str(exc).replace(f"{it.path}: ", "").replace(f"{it.name}: ", ""))
            continue
        return it, key, ch
    want = f" the channels {','.join(follow)} of the reference" if follow and layer is None and channels is None else " the layer and channels asked for"
    raise InputError(f"none of the {len(items)} renders has{want}" + first_reasons(reasons))


#: Most render headers read for the compression count (evenly spaced beyond
#: it, first and last included; about 1 ms each, in the main process before
#: the pass starts, so kept small: a render set comes from one configuration).
STORAGE_SAMPLE = 24


def _storage(items: Sequence[Item]) -> tuple[list[tuple[str, str]], int]:
    """(name, compression) of the render files (all, or :data:`STORAGE_SAMPLE` evenly spaced), and how many were looked at."""
    from ..io import read_layers

    files = [it for it in items if it.path is not None and it.skip is None]
    if len(files) > STORAGE_SAMPLE:
        files = [files[i] for i in np.linspace(0, len(files) - 1, STORAGE_SAMPLE).round().astype(int)]
    out = []
    for it in files:
        try:
            out.append((it.name, read_layers(it.path)[1]))
        except ReadError:
            continue
    return out, len(files)


def _default_name(item: Item, header: dict[str, Any], spp: float | None) -> str:
    """``"<renderer> <integrator> (<spp> spp, <folder>)"`` from the metadata, else ``parent/child`` of the folder."""
    from ..io.metadata import renderer_name

    folder = item.path.parent
    if folder.name == "renders" and (folder.parent / "reference.exr").is_file():  # the layout `ese render` writes
        folder = folder.parent
    who = renderer_name(header)
    if who:
        return f"{who} ({spp:g} spp, {folder.name})" if spp else f"{who} ({folder.name})"
    return f"{folder.parent.name}/{folder.name}" if folder.parent.name else folder.name


def _size_and_linearity(items: Sequence[Item], first: Item, img: Any, transfer: str | None) -> tuple[int, int] | None:
    """The renders' ``(height, width)`` when the first and last render agree (else ``None``); ``InputError`` for non-linear renders.

    A first render that is not linear (8-bit, sRGB: :func:`ese_toolkit.io.transfer.encoding_of`)
    stops the run with one line unless ``transfer`` names its decoding.
    """
    from ..io import read_header
    from ..io.transfer import encoding_of

    if img is None:
        return None
    why = encoding_of(img)
    if why is not None and transfer is None:
        raise InputError(
            f"the renders are not linear radiance: {first.name} is {why}; name their decoding with --input-transfer srgb "
            "(decode the sRGB curve) or --input-transfer linear (the values are linear as stored), or give float EXR renders"
        )
    size = (img.height, img.width)
    last = next((it for it in reversed(items) if it.path is not None and it.skip is None), first)
    if last is first:
        return size
    try:
        dw = read_header(last.path).get("dataWindow")
        other = (int(dw[1][1] - dw[0][1] + 1), int(dw[1][0] - dw[0][0] + 1))
    except Exception:  # no readable header or data window: no pre-check
        return None
    return size if other == size else None


def _inspect(items: Sequence[Item], first: Item, key: str, ch: tuple[str, ...],
             transfer: str | None = None) -> tuple[str, dict[str, Any], Any, dict[str, int], dict[str, int], list[str], tuple[int, int] | None]:
    """Pixel type, header and spp of the first render; compressions of all; lossy counts; the notes to warn with; the renders' size."""
    from ..io import read_image
    from ..io.exr import LOSSY_COMPRESSIONS
    from ..io.metadata import render_metadata

    notes: list[str] = []
    try:
        img = read_image(first.path, layer=key, channels=ch)
        meta = render_metadata(first.path, img.attributes, layer=key)
        pixel_type, header = img.pixel_type, img.attributes
    except ReadError:
        img, pixel_type, header, meta = None, "", {}, render_metadata(first.path)
    size = _size_and_linearity(items, first, img, transfer)
    if meta.ignored:
        notes.append(f"{first.name}: ignored header values that do not parse: {'; '.join(meta.ignored)}")
    counts: dict[str, int] = {}
    stored, looked = _storage(items)
    for _, c in stored:
        counts[c] = counts.get(c, 0) + 1
    types = set(pixel_type.split("+")) if pixel_type else {"half", "float"}
    lossy = {c: k for c, k in counts.items() if LOSSY_COMPRESSIONS.get(c, frozenset()) & types}
    if lossy:
        notes.append(
            f"{sum(lossy.values())} of {looked}{'' if looked == len(items) else f' sampled (of {len(items)})'} renders are stored with lossy compression "
            f"({', '.join(f'{c}: {k}' for c, k in lossy.items())}; {pixel_type or 'unknown'} pixels): "
            "compression error adds to (or hides) the rendering error; store renders with ZIP, PIZ or no compression"
        )
    total = sum(1 for it in items if it.path is not None and it.skip is None)
    return pixel_type, header, meta.spp, _per_render(counts, looked, total), _per_render(lossy, looked, total), notes, size


def _per_render(counts: dict[str, int], looked: int, total: int) -> dict[str, int]:
    """Counts over a sample of ``looked`` headers as counts over all ``total`` renders (largest remainders; exact for one compression).

    Examples
    --------
    >>> _per_render({"ZIP": 24}, 24, 40), _per_render({"ZIP": 12, "DWAA": 12}, 24, 41)
    ({'ZIP': 40}, {'ZIP': 21, 'DWAA': 20})
    """
    if not counts or looked >= total or looked <= 0:
        return dict(counts)
    raw = {c: k * total / looked for c, k in counts.items()}
    out = {c: int(v) for c, v in raw.items()}
    share = round(sum(raw.values())) - sum(out.values())
    for c in sorted(raw, key=lambda c: out[c] - raw[c])[:share]:
        out[c] += 1
    return out


def resolve_layout(
    items: Sequence[Item],
    reference: Any = None,
    *,
    read: ReadSpec | None = None,
    layer: str | None = None,
    channels: Sequence[str] | None = None,
    reference_layer: str | None = None,
    reference_channels: Sequence[str] | None = None,
    color: str = "luminance",
    warn: bool = True,
    input_transfer: str | None = None,
) -> Layout:
    """Fix the layer and channels of a run once, before any render is analysed.

    ``read``: the :class:`~ese_toolkit.spec.ReadSpec` (or its fields as the keywords; its ``crop`` is the items').

    Rules (see ``docs/inputs.md``):

    - The reference is read with ``reference_layer``/``reference_channels``;
      by default with the renders' choice (``layer``/``channels``), and when
      it does not have those, with its only R,G,B layer (unprefixed R,G,B
      first). With no choice at all, its default layer.
    - The renders are read with ``layer``/``channels`` as resolved on the
      first render that has them; with no choice, with the reference's
      channels (a render without them, such as a Y-only file among RGB, does
      not set the layout), else the first readable render's default.
    - Every file is then read with exactly that layer and those channels, so
      a render that differs is skipped with its reason.
    - In luminance mode the channels must be R,G,B (luminance) or one
      channel; anything else (``R,G,B,A``, ``X,Y,Z``) is refused with one line
      (``color="rgb"`` uses every channel).

    Also counts the renders' compressions and, with ``warn``, emits one
    :class:`LayoutWarning` when some are stored lossily (DWAA/DWAB for half
    and float, B44 for half, PXR24 for float) and one when the first render's
    time or spp header values do not parse.

    Non-linear renders (8-bit, sRGB: :mod:`ese_toolkit.io.transfer`) are refused unless
    ``input_transfer`` (``"srgb"``, ``"linear"``) names their decoding.

    Raises
    ------
    InputError
        An unusable reference, no render with the asked channels, channels
        that do not fit the colour mode, or non-linear renders without ``input_transfer``.

    Examples
    --------
    >>> import numpy as np
    >>> lay = resolve_layout([Item(0, "a", array=np.zeros((2, 2, 3)))], np.zeros((2, 2, 3)))
    >>> lay.n_channels, lay.quantity
    (3, 'luminance')
    """
    spec = read_spec(read, layer=layer, channels=channels, reference_layer=reference_layer, reference_channels=reference_channels, color=color,
                     input_transfer=input_transfer)
    layer, channels, color, transfer = spec.layer, spec.channels, spec.color, spec.input_transfer
    ref_key, ref_ch, ref_n, ref_default = _reference_layout(
        reference, layer=layer, channels=channels, reference_layer=spec.reference_layer, reference_channels=spec.reference_channels
    )
    if ref_ch is not None:
        ref_ch = _for_color(ref_ch, color, "reference's")
    if not items or items[0].path is None:
        return _array_layout(items, ref_n, color=color, transfer=transfer)
    follow = ref_ch if (ref_default and not (color == "luminance" and ref_ch == ("Y",))) else None
    first, key, ch = _render_layout(items, layer=layer, channels=channels, follow=follow)
    ch = _for_color(ch, color, "renders'")
    if COLOR_MODES[color].per_channel and ref_ch is not None and len(ref_ch) != len(ch):
        raise InputError(
            f"the reference has {len(ref_ch)} channels ({','.join(ref_ch)}), the renders {len(ch)} ({','.join(ch)}); "
            "choose matching ones with --channels/--reference-channels"
        )
    return _file_layout(items, first, key, ch, reference=(ref_key, ref_ch), color=color, transfer=transfer, warn=warn)


def _file_layout(items: Sequence[Item], first: Item, key: str, ch: tuple[str, ...], *, reference: tuple[Any, Any], color: str,
                 transfer: str | None, warn: bool) -> Layout:
    """The layout of render files once the layer and channels are chosen: storage, size, name, with the warnings."""
    pixel_type, header, spp, counts, lossy, notes, size = _inspect(items, first, key, ch, transfer)
    crop = next((it.crop for it in items if it.crop is not None), None)  # the region every item is read of (analysis.crop)
    if crop is not None and size is not None:
        size = cropped_size(size, crop, f"the renders ({first.name})")
    if warn:
        for note in notes:
            warnings.warn(note, LayoutWarning, stacklevel=4)
    formats = Counter(it.path.suffix.lower() for it in items if it.path is not None and it.skip is None)
    return Layout(layer=key, channels=ch, n_channels=len(ch), reference_layer=reference[0], reference_channels=reference[1], color=color,
                  resolved_from=first.name, compression=tuple(sorted(counts.items())), pixel_type=pixel_type, lossy=sum(lossy.values()),
                  default_name=_default_name(first, header, spp), transfer=transfer, render_size=size, formats=tuple(sorted(formats.items())),
                  notes=tuple(notes), crop=crop)


def _array_layout(items: Sequence[Item], ref_n: int | None, *, color: str, transfer: str | None) -> Layout:
    """The layout of array input: the channel count of the reference, else of the first array."""
    first = next((np.asarray(it.array) for it in items if it.array is not None and np.ndim(it.array) in (2, 3)), None)
    n = ref_n if ref_n is not None else (None if first is None else 1 if first.ndim == 2 else int(first.shape[2]))
    if color == "luminance" and n not in (None, 1, 3):
        raise InputError(f"luminance is computed from 3 channels (R,G,B) or one; the arrays have {n}: pass color='rgb' to use every channel")
    return Layout(n_channels=n, color=color, resolved_from="reference" if ref_n is not None else "first array", transfer=transfer,
                  crop=next((it.crop for it in items if it.crop is not None), None))


def mixed_inputs(names: Sequence[str], spp: Sequence[float], time_s: Sequence[float]) -> tuple[dict[str, Any] | None, str | None]:
    """What is mixed among the used renders (file formats, samples per pixel, known times), and the one warning line.

    A set that mixes them is rarely one configuration run many times (a
    reference or a render of another run among the renders); the analysis
    warns once and records the counts (``options["mixed"]``).

    Examples
    --------
    >>> mixed, note = mixed_inputs(["a.exr", "b.exr", "c.png"], [4, 4, float("nan")], [0.1, 0.2, float("nan")])
    >>> mixed["formats"], mixed["times_known"]
    ({'.exr': 2, '.png': 1}, 2)
    >>> note.split(":")[0]
    'mixed inputs among the 3 renders'
    >>> mixed_inputs(["a.exr", "b.exr"], [4, 4], [0.1, 0.2])
    (None, None)
    """
    formats = Counter(Path(n).suffix.lower() for n in names if Path(n).suffix)
    s, t = np.asarray(spp, dtype=np.float64), np.asarray(time_s, dtype=np.float64)
    counts = Counter("unknown" if not np.isfinite(x) else f"{x:g}" for x in s)
    known_t = int(np.sum(np.isfinite(t) & (t > 0)))
    mixed: dict[str, Any] = {}
    parts = []
    if len(formats) > 1:
        mixed["formats"] = dict(sorted(formats.items()))
        parts.append("formats " + ", ".join(f"{k}: {v}" for k, v in mixed["formats"].items()))
    if len(counts) > 1 and set(counts) != {"unknown"}:
        mixed["spp"] = dict(counts)
        parts.append("spp " + ", ".join(f"{k}: {v}" for k, v in counts.items()))
    if 0 < known_t < len(t):
        mixed["times_known"] = known_t
        parts.append(f"render times known for {known_t} of {len(t)} (nothing is time-normalised without every render's time)")
    if not mixed:
        return None, None
    return mixed, (f"mixed inputs among the {len(names)} renders: {'; '.join(parts)}; "
                   "a set should be one configuration rendered many times (is a reference or another run's render among them?)")
