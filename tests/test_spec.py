"""Typed settings: ReadSpec (validated read options) and PassSpec (the pass settings and their cache key, field by field)."""

import dataclasses

import numpy as np
import pytest

import ese_toolkit as ese
from ese_toolkit.errors import InputError
from ese_toolkit.spec import PASS_SPECS, ErrorPass, PassSpec, ReadSpec, pass_spec, read_spec, register_pass_spec, unkeyed

# Every field of every pass spec, with its decision. A new field fails here until it is added to this table,
# which is the point: someone decides whether it shapes the cached results.
DECISIONS = {
    "mean": {"keyed": {"layer", "channels", "transfer", "shape", "n_channels"}, "unkeyed": {"spill", "spill_color"}},
    "error": {"keyed": {"layer", "channels", "transfer", "shape", "n_channels", "ref_scalar", "color", "relative", "convention",
                        "accumulate_pixels", "reference_digest", "riders", "gates_levels", "gates_skewness", "gates_n_channels",
                        "gates_reference", "gates_reference_digest"},
              "unkeyed": {"spill"}},
    "gates": {"keyed": {"layer", "channels", "transfer", "shape", "n_channels", "levels", "skewness", "color", "reference", "reference_digest"},
              "unkeyed": set()},
    "selfconv": {"keyed": {"layer", "channels", "transfer", "shape", "n_channels", "reference", "color"}, "unkeyed": set()},
}


def test_every_field_has_a_recorded_key_decision():
    assert set(PASS_SPECS) == set(DECISIONS)
    for stage, cls in PASS_SPECS.items():
        got = {"keyed": set(), "unkeyed": set()}
        for f in dataclasses.fields(cls):
            assert "key" in f.metadata, f"{cls.__name__}.{f.name} has no key decision"
            got["keyed" if f.metadata["key"] else "unkeyed"].add(f.name)
            if not f.metadata["key"]:
                assert f.metadata["why"], f"{cls.__name__}.{f.name}: an unkeyed field says why"
        assert got == DECISIONS[stage], f"{stage}: fields changed; record the decision in DECISIONS"


def test_a_field_without_a_decision_is_refused():
    @dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
    class Careless(PassSpec):
        stage = "careless"
        tile: int = 8  # neither keyed() nor unkeyed(why)

    with pytest.raises(TypeError, match="declare tile with keyed"):
        register_pass_spec(Careless)
    with pytest.raises(ValueError, match="say why"):
        unkeyed("")


def _value(f, cls):
    """A value different from the field's default, of a plausible type."""
    d = f.default
    if f.name in ("ref_scalar", "reference", "gates_reference"):
        return np.ones((2, 2))
    if isinstance(d, bool):
        return not d
    if isinstance(d, tuple):
        return (7, 9)
    if isinstance(d, str):
        return d + "x"
    return 3 if f.name.endswith("channels") and "n_" in f.name else ("A",) if f.name == "channels" else "v"


@pytest.mark.parametrize("stage", sorted(DECISIONS))
def test_key_changes_with_every_keyed_field_and_only_those(stage):
    cls = PASS_SPECS[stage]
    base = cls(shape=(2, 2))
    k0 = base.key_options("1.0")
    assert k0["stage"] == stage and k0["toolkit"] == "1.0"
    for f in dataclasses.fields(cls):
        if f.name == "shape":
            other = dataclasses.replace(base, shape=(2, 3))
        else:
            other = dataclasses.replace(base, **{f.name: _value(f, cls)})
        changed = other.key_options("1.0") != k0
        assert changed == f.metadata["key"], f"{stage}.{f.name}: key {'unchanged' if f.metadata['key'] else 'changed'}"
    assert cls(shape=(2, 2)).key_options("1.1") != k0  # the toolkit version too


def test_arrays_enter_the_key_by_content():
    a = np.arange(6.0).reshape(2, 3)
    k = ErrorPass(ref_scalar=a).key_options("0")
    assert k == ErrorPass(ref_scalar=a.copy()).key_options("0")
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], 10)  # one ulp
    assert ErrorPass(ref_scalar=b).key_options("0") != k
    assert ErrorPass(ref_scalar=a.astype(np.float32)).key_options("0") != k


def test_a_dict_is_converted_and_an_unknown_key_refused():
    s = pass_spec("gates", {"levels": (8, 16), "shape": (4, 4)})
    assert isinstance(s, PASS_SPECS["gates"]) and s.levels == (8, 16)
    assert s.kwargs()["levels"] == (8, 16) and set(s.kwargs()) == {f.name for f in dataclasses.fields(s)}
    with pytest.raises(TypeError, match="no field tile_size"):
        pass_spec("gates", {"tile_size": 8})
    with pytest.raises(ValueError, match="stage 'error'"):
        pass_spec("mean", ErrorPass())


def test_readspec_validates_at_construction():
    assert ReadSpec(channels=["R", "G", "B"], crop=[1, 2, 3, 4], input_transfer="SRGB") == ReadSpec(
        channels=("R", "G", "B"), crop=(1, 2, 3, 4), input_transfer="srgb")
    for bad, match in [({"color": "grey"}, "color must be one of"), ({"channels": "RGB"}, "channels must be a sequence"),
                       ({"channels": []}, "channels must be"), ({"layer": 3}, "layer must be a string"),
                       ({"crop": (0, 0, 0, 4)}, "crop must be"), ({"input_transfer": "gamma"}, "input_transfer must be one of"),
                       ({"reference_channels": ("R", "")}, "reference_channels must be")]:
        with pytest.raises(InputError, match=match):
            ReadSpec(**bad)
    with pytest.raises(TypeError, match="got colour"):
        ReadSpec.from_options(colour="rgb")
    spec = ReadSpec(layer="beauty", color="rgb")
    assert ReadSpec.from_options(**spec.options()) == spec


def test_read_spec_merges_keywords_and_refuses_both():
    assert read_spec(None, layer="a", color="rgb") == ReadSpec(layer="a", color="rgb")
    spec = ReadSpec(color="rgb")
    assert read_spec(spec, layer=None, color="luminance") is spec  # keywords at their defaults
    with pytest.raises(InputError, match="not both; got read= and layer"):
        read_spec(spec, layer="beauty")
    with pytest.raises(TypeError, match="ReadSpec or None"):
        read_spec({"layer": "a"})


def test_analyze_with_read_equals_the_keywords():
    rng = np.random.default_rng(4)
    renders = [rng.normal(0.5, 0.1, (12, 10, 3)) for _ in range(6)]
    ref = np.full((12, 10, 3), 0.5)
    a = ese.analyze(renders, ref, color="rgb", crop=(1, 2, 6, 8), workers=1, examples=False, warn=False)
    b = ese.analyze(renders, ref, read=ReadSpec(color="rgb", crop=(1, 2, 6, 8)), workers=1, examples=False, warn=False)
    c = ese.analyze(renders, ref, workers=1, examples=False, warn=False)
    np.testing.assert_array_equal(a.mse, b.mse)
    np.testing.assert_array_equal(a.power_image, b.power_image)
    assert a.width == 6 and a.height == 8 and b.options["color"] == "rgb"
    assert not np.array_equal(a.mse, c.mse)  # the read spec was used, not ignored
    with pytest.raises(InputError, match="not both"):
        ese.analyze(renders, ref, read=ReadSpec(color="rgb"), crop=(0, 0, 4, 4), workers=1)


def test_convergence_with_read_equals_the_keywords_and_refuses_what_it_does_not_use():
    from ese_toolkit.render.toy import reference, render

    ref = reference(16, 16)
    sets = [[render("is", width=16, height=16, spp=s, seed=1000 * s + k) for k in range(12)] for s in (1, 4, 16)]
    kw = {"reference": ref, "budgets": [1, 4, 16], "n_boot": 100, "self_check": False}
    a = ese.convergence(sets, color="rgb", crop=(2, 0, 8, 12), **kw)
    b = ese.convergence(sets, read=ReadSpec(color="rgb", crop=(2, 0, 8, 12)), **kw)
    c = ese.convergence(sets, **kw)
    assert a.beta.value == b.beta.value and a.beta.value != c.beta.value
    with pytest.raises(InputError, match="reference_layer, which this command does not use"):
        ese.convergence(sets, read=ReadSpec(reference_layer="beauty"), **kw)


def test_check_and_compare_with_read_equal_the_keywords():
    rng = np.random.default_rng(9)
    ref = np.full((24, 20, 3), 0.5)
    renders = [ref + rng.normal(0, 0.1, ref.shape) for _ in range(12)]
    kw = {"workers": 1}
    a = ese.check(renders, ref, color="rgb", crop=(2, 4, 12, 16), **kw)
    b = ese.check(renders, ref, read=ReadSpec(color="rgb", crop=(2, 4, 12, 16)), **kw)
    c = ese.check(renders, ref, **kw)
    assert a.to_dict() == b.to_dict() and a.to_dict() != c.to_dict()
    with pytest.raises(InputError, match="not both"):
        ese.check(renders, ref, read=ReadSpec(color="rgb"), color="rgb", layer="x")
    base = ese.analyze([x * 0.98 for x in renders], ref, crop=(2, 4, 12, 16), workers=1, examples=False, warn=False)
    d = ese.compare(base, renders, reference=ref, read=ReadSpec(crop=(2, 4, 12, 16)), n_boot=200, workers=1)
    e = ese.compare(base, renders, reference=ref, crop=(2, 4, 12, 16), n_boot=200, workers=1)
    assert d.ratio == e.ratio and d.verdict == e.verdict and d.bias.to_dict() == e.bias.to_dict()
