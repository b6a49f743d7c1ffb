"""Typed settings: what a run reads (:class:`ReadSpec`) and what a pass sends its workers (:class:`PassSpec`).

:class:`ReadSpec` is the one set of read options the four commands share
(``analyze``, ``check``, ``compare``, ``convergence`` take ``read=`` or the
same keywords, and ``ese_toolkit.cli._common`` declares their options once):
validated when it is built, so a bad option stops a run before any file is
opened.

:class:`PassSpec` replaces the settings dict a pass used to send to its
workers. Each pass stage has its subclass (:data:`PASS_SPECS`); every field
is declared with :func:`keyed` (it shapes the chunk results, so it enters the
cache key, :meth:`PassSpec.key_options`) or :func:`unkeyed` (it does not,
and says why), so a new field cannot be left out of the key silently: a
field declared with neither is refused when the class is registered
(:func:`register_pass_spec`).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from ._validate import check_choice, check_names, check_optional_str

__all__ = ["ReadSpec", "read_spec", "read_options", "PassSpec", "MeanPass", "ErrorPass", "GatesPass", "SelfConvPass", "PASS_SPECS", "keyed", "unkeyed",
           "pass_spec", "register_pass_spec"]


@dataclass(frozen=True)
class ReadSpec:
    """What every file of a run is read as: layers, channels, colour mode, region, decoding.

    Attributes
    ----------
    layer, channels
        The renders' EXR layer (or part) and channels; ``None``: the layout
        rules of :func:`ese_toolkit.analysis.layout.resolve_layout`.
    reference_layer, reference_channels
        The reference's; ``None``: the renders' choice, else its only R,G,B layer.
    color
        A key of :data:`ese_toolkit.color.COLOR_MODES` (``"luminance"``, ``"rgb"``).
    crop
        ``(x, y, w, h)`` in pixels of the data window (:mod:`ese_toolkit.analysis.crop`); ``None``: the whole image.
    input_transfer
        How 8-bit or sRGB files are decoded (:data:`ese_toolkit.io.transfer.INPUT_TRANSFERS`); ``None``: refused.

    Examples
    --------
    >>> ReadSpec(channels=["R", "G", "B"], crop=[0, 0, 8, 8]).channels
    ('R', 'G', 'B')
    >>> ReadSpec(color="grey")
    Traceback (most recent call last):
    ...
    ese_toolkit.errors.InputError: color must be one of 'luminance', 'rgb'; got 'grey'
    """

    layer: str | None = None
    channels: tuple[str, ...] | None = None
    reference_layer: str | None = None
    reference_channels: tuple[str, ...] | None = None
    color: str = "luminance"
    crop: tuple[int, int, int, int] | None = None
    input_transfer: str | None = None

    def __post_init__(self) -> None:
        from .analysis.crop import check_crop
        from .color import COLOR_MODES
        from .io.transfer import check_transfer

        checked = {
            "layer": check_optional_str("layer", self.layer),
            "channels": check_names("channels", self.channels),
            "reference_layer": check_optional_str("reference_layer", self.reference_layer),
            "reference_channels": check_names("reference_channels", self.reference_channels),
            "color": check_choice("color", self.color, COLOR_MODES),
            "crop": check_crop(self.crop),
            "input_transfer": check_transfer(self.input_transfer),
        }
        for name, value in checked.items():  # frozen: normalised once, here
            object.__setattr__(self, name, value)

    @classmethod
    def from_options(cls, **options: Any) -> ReadSpec:
        """The spec of the keywords the four APIs take (``layer=``, ``channels=``, ..., ``input_transfer=``); ``TypeError`` for another.

        Examples
        --------
        >>> ReadSpec.from_options(layer="beauty", color="rgb")
        ReadSpec(layer='beauty', channels=None, reference_layer=None, reference_channels=None, color='rgb', crop=None, input_transfer=None)
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise TypeError(f"read options are {', '.join(sorted(names))}; got {', '.join(unknown)}")
        return cls(**options)

    def options(self) -> dict[str, Any]:
        """The keywords that build this spec again (``ReadSpec.from_options(**spec.options()) == spec``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def read_spec(read: ReadSpec | None = None, **options: Any) -> ReadSpec:
    """``read``, or the :class:`ReadSpec` of the keywords when it is ``None``; ``InputError`` when both set something.

    The four APIs call it with their read keywords, so ``read=ReadSpec(...)``
    and the keywords mean the same, and a keyword given beside ``read=`` is
    never silently ignored.

    Examples
    --------
    >>> read_spec(None, layer="beauty").layer, read_spec(ReadSpec(color="rgb"), layer=None).color
    ('beauty', 'rgb')
    """
    if read is None:
        return ReadSpec.from_options(**options)
    if not isinstance(read, ReadSpec):
        raise TypeError(f"read must be a ReadSpec or None; got {type(read).__name__}")
    default = ReadSpec()
    given = [k for k, v in options.items() if v is not None and v != getattr(default, k, None)]
    if given:
        from .errors import InputError

        raise InputError(f"give the read options in read= or as keywords, not both; got read= and {', '.join(given)}")
    return read


def read_options(read: ReadSpec | None = None, **keywords: Any) -> dict[str, Any]:
    """The validated values of the read keywords an API takes (:func:`read_spec`), as keywords again.

    For an API that takes only some of the read options: a ``read=`` spec
    that sets another (``reference_layer`` for ``convergence``) is refused
    with ``InputError`` rather than ignored.

    Examples
    --------
    >>> read_options(ReadSpec(layer="beauty"), layer=None, crop=None)
    {'layer': 'beauty', 'crop': None}
    """
    spec = read_spec(read, **keywords)
    default = ReadSpec()
    unused = [f.name for f in fields(spec) if f.name not in keywords and getattr(spec, f.name) != getattr(default, f.name)]
    if unused:
        from .errors import InputError

        raise InputError(f"read sets {', '.join(unused)}, which this command does not use; got read={spec!r}")
    return {k: getattr(spec, k) for k in keywords}


def keyed(default: Any = None) -> Any:
    """A :class:`PassSpec` field that shapes the chunk results: it enters the cache key."""
    return field(default=default, metadata={"key": True})


def unkeyed(why: str, default: Any = None) -> Any:
    """A :class:`PassSpec` field that does not shape the results (``why`` says why): it stays out of the cache key."""
    if not why:
        raise ValueError("an unkeyed field must say why it does not affect the results")
    return field(default=default, metadata={"key": False, "why": why})


def _key_value(value: Any) -> Any:
    """A field's value as it enters the cache key: arrays by shape, dtype and SHA-256; tuples as lists."""
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        return [list(a.shape), str(a.dtype), hashlib.sha256(a.tobytes()).hexdigest()]
    return list(value) if isinstance(value, tuple) else value


@dataclass(frozen=True, eq=False, kw_only=True)
class PassSpec:
    """What one pass's chunk reduction reads, sent once per pass to every worker.

    The fields are the keyword arguments of the stage's chunk function
    (:func:`ese_toolkit.analysis.stages.pass_kind`; :meth:`kwargs`). A
    subclass per stage adds its own (:data:`PASS_SPECS`).
    """

    stage: ClassVar[str] = ""

    layer: str | None = keyed()
    channels: tuple[str, ...] | None = keyed()
    transfer: str | None = keyed()
    shape: tuple[int, int] = keyed((0, 0))
    n_channels: int | None = keyed()

    def kwargs(self) -> dict[str, Any]:
        """The chunk function's keyword arguments."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def key_options(self, toolkit: str) -> dict[str, Any]:
        """The options of the cache key (:func:`ese_toolkit.cache.chunk_key`): the stage, ``toolkit`` and every keyed field."""
        opts: dict[str, Any] = {"stage": self.stage, "toolkit": toolkit}
        for f in _decided(type(self)):
            if f.metadata["key"]:
                opts[f.name] = _key_value(getattr(self, f.name))
        return opts

    def replace_arrays(self, fn: Callable[[str, np.ndarray], Any]) -> PassSpec:
        """A copy with each array field ``a`` replaced by ``fn(name, a)`` (how large arrays travel to pool workers)."""
        changes = {f.name: fn(f.name, v) for f in fields(self) if isinstance(v := getattr(self, f.name), np.ndarray)}
        return dataclasses.replace(self, **changes) if changes else self

    def resolve(self, fn: Callable[[Any], Any]) -> PassSpec:
        """A copy with every field ``v`` replaced by ``fn(v)`` (a worker maps what :meth:`replace_arrays` wrote)."""
        changes = {f.name: new for f in fields(self) if (new := fn(old := getattr(self, f.name))) is not old}
        return dataclasses.replace(self, **changes) if changes else self


def _decided(cls: type) -> tuple[dataclasses.Field, ...]:
    """The fields of a :class:`PassSpec` class; ``TypeError`` naming any declared without :func:`keyed` or :func:`unkeyed`."""
    out = fields(cls)
    missing = [f.name for f in out if "key" not in f.metadata]
    if missing:
        raise TypeError(f"{cls.__name__}: declare {', '.join(missing)} with keyed() or unkeyed(why): does it shape the cached results?")
    return out


_SPILL_WHY = "where decoded planes are kept between passes (the same bits either way)"


@dataclass(frozen=True, eq=False, kw_only=True)
class MeanPass(PassSpec):
    """Pass 1 of a reference-less analysis: the renders' pixel moments (:func:`ese_toolkit.analysis.reduce.mean_chunk`)."""

    stage: ClassVar[str] = "mean"
    spill: str | None = unkeyed(_SPILL_WHY)
    spill_color: str = unkeyed(_SPILL_WHY, "luminance")


@dataclass(frozen=True, eq=False, kw_only=True)
class ErrorPass(PassSpec):
    """The analysis' error pass (:func:`ese_toolkit.analysis.reduce.error_chunk`)."""

    stage: ClassVar[str] = "error"
    ref_scalar: np.ndarray | None = keyed()
    color: str = keyed("luminance")
    relative: str | None = keyed()
    convention: str = keyed("normalized")
    accumulate_pixels: bool = keyed(True)
    reference_digest: str | None = keyed()
    spill: str | None = unkeyed(_SPILL_WHY)
    #: Accumulators fed from this pass's decode (:class:`ese_toolkit.analysis.stages.Riders`): ``"selfconv"``, ``"gates"``.
    riders: tuple[str, ...] = keyed(())
    #: The ``"gates"`` rider's options (:class:`ese_toolkit.gates.accumulate.GateAccumulator`).
    gates_levels: tuple[int, ...] = keyed(())
    gates_skewness: bool = keyed(True)
    gates_n_channels: int | None = keyed()
    gates_reference: np.ndarray | None = keyed()
    gates_reference_digest: str | None = keyed()


@dataclass(frozen=True, eq=False, kw_only=True)
class GatesPass(PassSpec):
    """The bias gate's pass: the tile pyramid of moments (:func:`ese_toolkit.gates.stream.gate_chunk`)."""

    stage: ClassVar[str] = "gates"
    levels: tuple[int, ...] = keyed(())
    skewness: bool = keyed(True)
    color: str = keyed("luminance")
    reference: np.ndarray | None = keyed()
    reference_digest: str | None = keyed()


@dataclass(frozen=True, eq=False, kw_only=True)
class SelfConvPass(PassSpec):
    """Self-convergence's pass: disjoint k-groups (:func:`ese_toolkit.rates.stream.selfconv_chunk`)."""

    stage: ClassVar[str] = "selfconv"
    reference: np.ndarray | None = keyed()
    color: str = keyed("luminance")


#: Stage name -> its :class:`PassSpec` class.
PASS_SPECS: dict[str, type[PassSpec]] = {}


def register_pass_spec(cls: type[PassSpec]) -> type[PassSpec]:
    """Make ``cls`` the spec of its stage; ``TypeError`` when a field has no key decision."""
    if not (isinstance(cls, type) and issubclass(cls, PassSpec) and cls.stage):
        raise TypeError(f"expected a PassSpec subclass with a stage; got {cls!r}")
    _decided(cls)
    PASS_SPECS[cls.stage] = cls
    return cls


for _cls in (MeanPass, ErrorPass, GatesPass, SelfConvPass):
    register_pass_spec(_cls)


def pass_spec(stage: str, spec: PassSpec | Mapping[str, Any]) -> PassSpec:
    """``spec`` as the :class:`PassSpec` of ``stage`` (a mapping of its fields is converted; an unknown field is a ``TypeError``).

    Examples
    --------
    >>> pass_spec("mean", {"shape": (4, 4)}).key_options("0")
    {'stage': 'mean', 'toolkit': '0', 'layer': None, 'channels': None, 'transfer': None, 'shape': [4, 4], 'n_channels': None}
    """
    if isinstance(spec, PassSpec):
        if spec.stage != stage:
            raise ValueError(f"a {type(spec).__name__} is the spec of stage {spec.stage!r}; got stage {stage!r}")
        return spec
    if stage not in PASS_SPECS:
        raise ValueError(f"no PassSpec for stage {stage!r}; known: {sorted(PASS_SPECS)}")
    cls = PASS_SPECS[stage]
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(spec) - names)
    if unknown:
        raise TypeError(f"{cls.__name__} has no field {', '.join(unknown)}: declare it there with keyed() or unkeyed(why)")
    return cls(**dict(spec))
