"""A render-test-suite-like set of small Mitsuba 3 scenes, as Mitsuba dicts (for ``calibrate_suite.py``).

Each :class:`Scene` builds its Mitsuba dict without the integrator
(:func:`scene_dict` adds it): point, spot and directional lights, rough
plastic, textured and projector emitters (procedural textures from numpy
through ``mi.Bitmap``), directly seen constant emitters and a wall under a
constant environment (deterministic regions), an orthographic sensor, a
224x224 image at 1 spp, a homogeneous medium (``volpath``), per-vertex
colours, glossy and smooth conductors, dielectrics and environment maps.
Every film is a box-filtered ``hdrfilm`` whose sides are multiples of 32
(Mitsuba's scalar block size), so distinct seeds never share sampler seeds.

    python benchmarks/suite_scenes.py          # lists the scenes

References
----------
.. [1] W. Jakob et al. Mitsuba 3 renderer, https://mitsuba-renderer.org, 2022.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Scene", "SCENES", "scene_dict", "spp_for", "BUDGET", "RUNS"]

#: Samples of one seed set (the peer suite's rule: 2e6 samples per scene), split into :data:`RUNS` renders.
BUDGET = 2_000_000
#: Independent renders per seed set.
RUNS = 32


@dataclass(frozen=True)
class Scene:
    """One scene: ``build(mi, size)`` returns the dict without integrator; ``integrator`` and ``max_depth`` its defaults.

    ``depth_cut``: the lowered ``max_depth`` of the depth-cut case (None: not cut).
    """

    name: str
    build: Callable[[Any, int], dict[str, Any]]
    size: int = 32
    integrator: str = "path"
    max_depth: int = 6
    depth_cut: int | None = None
    what: str = ""


def spp_for(size: int) -> int:
    """Samples per pixel of each render: ``max(1, round(BUDGET / (pixels * RUNS)))``."""
    return max(1, round(BUDGET / (size * size * RUNS)))


def scene_dict(mi: Any, scene: Scene, *, integrator: str | None = None, max_depth: int | None = None, moment: bool = False) -> dict[str, Any]:
    """The full Mitsuba dict of ``scene`` with its (or the given) integrator, wrapped in ``moment`` when asked."""
    d = scene.build(mi, scene.size)
    integ: dict[str, Any] = {"type": integrator or scene.integrator}
    if integ["type"] != "direct":
        integ["max_depth"] = int(max_depth if max_depth is not None else scene.max_depth)
    d["integrator"] = {"type": "moment", "nested": integ} if moment else integ
    return d


# --------------------------------------------------------------------------- building blocks


def _T(mi: Any) -> Any:
    return mi.ScalarTransform4f()


def _film(size: int) -> dict[str, Any]:
    return {"type": "hdrfilm", "width": size, "height": size, "rfilter": {"type": "box"}, "pixel_format": "rgb"}


def _persp(mi: Any, size: int, origin, target=(0, 0, 0), fov: float = 40.0, up=(0, 1, 0)) -> dict[str, Any]:
    return {"type": "perspective", "fov": fov, "to_world": _T(mi).look_at(origin=list(origin), target=list(target), up=list(up)),
            "film": _film(size), "sampler": {"type": "independent"}}


def _diffuse(rgb) -> dict[str, Any]:
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(rgb)}}


def _floor(mi: Any, bsdf: dict[str, Any] | None = None, y: float = -1.0, s: float = 4.0) -> dict[str, Any]:
    return {"type": "rectangle", "to_world": _T(mi).translate([0, y, 0]).rotate([1, 0, 0], -90).scale(s),
            "bsdf": bsdf or _diffuse((0.6, 0.6, 0.6))}


def _sphere(center, radius: float, bsdf: dict[str, Any]) -> dict[str, Any]:
    return {"type": "sphere", "center": list(center), "radius": radius, "bsdf": bsdf}


def _area_rect(mi: Any, y: float, s: float, radiance) -> dict[str, Any]:
    rad = radiance if isinstance(radiance, dict) else {"type": "rgb", "value": list(radiance)}
    return {"type": "rectangle", "to_world": _T(mi).translate([0, y, 0]).rotate([1, 0, 0], 90).scale(s),
            "emitter": {"type": "area", "radiance": rad}, "bsdf": _diffuse((0, 0, 0))}


def _texture(h: int, w: int, *, kind: str) -> np.ndarray:
    """A procedural RGB texture: ``checker``, ``gradient`` or ``sky`` (deterministic)."""
    y, x = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    if kind == "checker":
        c = ((np.floor(x * 8) + np.floor(y * 8)) % 2)[..., None]
        return (0.2 + 0.7 * c * np.array([1.0, 0.8, 0.5])).astype(np.float32)
    if kind == "gradient":
        return np.stack([0.2 + 1.5 * x, 0.3 + 1.2 * y, 1.0 + 0.5 * np.sin(6 * x * y)], axis=-1).astype(np.float32)
    sun = np.exp(-((x - 0.3) ** 2 + (y - 0.25) ** 2) / 0.002)[..., None] * 40.0
    sky = (0.3 + 0.7 * (1 - y))[..., None] * np.array([0.5, 0.7, 1.0])
    return (sky * (y < 0.5)[..., None] + 0.1 + sun).astype(np.float32)


def _bitmap(mi: Any, arr: np.ndarray, **extra: Any) -> dict[str, Any]:
    return {"type": "bitmap", "bitmap": mi.Bitmap(arr), "raw": True, **extra}


def _base(mi: Any, size: int, **shapes: Any) -> dict[str, Any]:
    return {"type": "scene", "sensor": _persp(mi, size, (0, 1.0, 4.5), (0, -0.3, 0)), **shapes}


# --------------------------------------------------------------------------- scenes


def _point_diffuse(mi, size):
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, _diffuse((0.8, 0.3, 0.2))),
                 light={"type": "point", "position": [1.0, 2.0, 1.5], "intensity": {"type": "rgb", "value": [12.0] * 3}})


def _point_roughplastic(mi, size):
    bsdf = {"type": "roughplastic", "distribution": "beckmann", "alpha": 0.1, "diffuse_reflectance": {"type": "rgb", "value": [0.2, 0.3, 0.7]}}
    return _base(mi, size, floor=_floor(mi, bsdf), ball=_sphere((0, -0.4, 0), 0.6, bsdf),
                 light={"type": "point", "position": [-1.0, 2.0, 1.0], "intensity": {"type": "rgb", "value": [10.0] * 3}})


def _point_sharp_plastic(mi, size):
    bsdf = {"type": "roughplastic", "distribution": "beckmann", "alpha": 0.03, "diffuse_reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.2]}}
    return _base(mi, size, floor=_floor(mi, bsdf), ball=_sphere((0.2, -0.4, 0), 0.6, bsdf),
                 light={"type": "point", "position": [1.0, 1.5, 2.0], "intensity": {"type": "rgb", "value": [10.0] * 3}})


def _point_glossy_floor(mi, size):
    floor = {"type": "roughconductor", "material": "Ag", "alpha": 0.08}
    bsdf = {"type": "roughplastic", "distribution": "ggx", "alpha": 0.05, "diffuse_reflectance": {"type": "rgb", "value": [0.3, 0.6, 0.3]}}
    return _base(mi, size, floor=_floor(mi, floor), ball=_sphere((0, -0.4, 0), 0.6, bsdf),
                 light={"type": "point", "position": [-0.8, 1.8, 1.2], "intensity": {"type": "rgb", "value": [10.0] * 3}})


def _area_roughplastic(mi, size):
    bsdf = {"type": "roughplastic", "distribution": "ggx", "alpha": 0.05, "diffuse_reflectance": {"type": "rgb", "value": [0.7, 0.2, 0.2]}}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, bsdf), light=_area_rect(mi, 2.5, 0.5, (8.0, 8.0, 8.0)))


def _cbox(mi, size):
    d = mi.cornell_box()
    d["sensor"]["film"] = _film(size)
    d.pop("integrator", None)
    return d


def _cbox_glass(mi, size):
    d = _cbox(mi, size)
    d["small-box"] = _sphere((0.35, -0.6, 0.3), 0.35, {"type": "dielectric", "int_ior": 1.5})
    return d


def _cbox_roughglass(mi, size):
    d = _cbox(mi, size)
    d["small-box"] = _sphere((0.35, -0.6, 0.3), 0.35, {"type": "roughdielectric", "alpha": 0.2, "int_ior": 1.5})
    return d


def _textured_emitter(mi, size):
    rad = _bitmap(mi, _texture(32, 32, kind="gradient"))
    return {"type": "scene", "sensor": _persp(mi, size, (0, 0, 3.2), (0, 0, 0)),
            "wall": {"type": "rectangle", "to_world": _T(mi).scale(1.0), "emitter": {"type": "area", "radiance": rad},
                     "bsdf": _diffuse((0, 0, 0))},
            "ball": _sphere((0.6, -0.5, 0.8), 0.35, _diffuse((0.7, 0.7, 0.7)))}


def _projector(mi, size):
    irr = _bitmap(mi, _texture(64, 64, kind="checker"))
    proj = {"type": "projector", "irradiance": irr, "fov": 40, "scale": 6.0,
            "to_world": _T(mi).look_at(origin=[0.5, 2.0, 2.0], target=[0, -1, 0], up=[0, 1, 0])}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.5, 0), 0.5, _diffuse((0.8, 0.8, 0.8))), light=proj)


def _constant_emitter_seen(mi, size):
    return {"type": "scene", "sensor": _persp(mi, size, (0, 0, 3.0), (0, 0, 0)),
            "panel": {"type": "rectangle", "to_world": _T(mi).translate([-0.4, 0, 0]).scale(0.7),
                      "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [0.73, 0.41, 0.9]}}, "bsdf": _diffuse((0, 0, 0))},
            "ball": _sphere((0.7, 0, 0.3), 0.4, _diffuse((0.6, 0.6, 0.6)))}


def _constant_env_wall(mi, size):
    return {"type": "scene", "sensor": _persp(mi, size, (0, 0, 3.0), (0, 0, 0)),
            "wall": {"type": "rectangle", "to_world": _T(mi).translate([0, -0.5, 0]).scale([1.0, 0.5, 1.0]), "bsdf": _diffuse((0.5, 0.5, 0.5))},
            "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.83, 0.83, 0.83]}}}


def _ortho(mi, size):
    sensor = {"type": "orthographic", "to_world": _T(mi).look_at(origin=[0, 3, 3], target=[0, -0.5, 0], up=[0, 1, 0]).scale([2.2, 2.2, 1]),
              "film": _film(size), "sampler": {"type": "independent"}}
    return {"type": "scene", "sensor": sensor, "floor": _floor(mi), "ball": _sphere((0, -0.4, 0), 0.6, _diffuse((0.3, 0.7, 0.3))),
            "light": _area_rect(mi, 2.5, 1.0, (4.0, 4.0, 4.0))}


def _large_1spp(mi, size):
    bsdf = {"type": "roughplastic", "alpha": 0.2, "diffuse_reflectance": {"type": "rgb", "value": [0.8, 0.5, 0.2]}}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, bsdf), light=_area_rect(mi, 2.5, 0.6, (6.0, 6.0, 6.0)))


def _medium(mi, size):
    med = {"type": "homogeneous", "albedo": {"type": "rgb", "value": [0.8, 0.8, 0.8]}, "sigma_t": 1.5, "scale": 1.0}
    cube = {"type": "cube", "to_world": _T(mi).translate([0, -0.4, 0]).scale(0.6), "interior": med, "bsdf": {"type": "null"}}
    return _base(mi, size, floor=_floor(mi), cube=cube, light=_area_rect(mi, 2.5, 0.5, (8.0, 8.0, 8.0)))


def _spot(mi, size):
    spot = {"type": "spot", "cutoff_angle": 25.0, "beam_width": 18.0, "intensity": {"type": "rgb", "value": [20.0] * 3},
            "to_world": _T(mi).look_at(origin=[0, 2.5, 1.0], target=[0, -1, 0], up=[0, 0, 1])}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0.3, -0.5, 0), 0.5, _diffuse((0.8, 0.8, 0.3))), light=spot)


def _directional_glossy(mi, size):
    cond = {"type": "roughconductor", "material": "Au", "alpha": 0.15}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, cond),
                 sun={"type": "directional", "direction": [-0.3, -1, -0.4], "irradiance": {"type": "rgb", "value": [3.0] * 3}},
                 env={"type": "constant", "radiance": {"type": "rgb", "value": [0.1, 0.1, 0.15]}})


def _envmap_diffuse(mi, size):
    env = {"type": "envmap", "bitmap": mi.Bitmap(_texture(64, 128, kind="sky"))}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, _diffuse((0.7, 0.7, 0.7))), env=env)


def _envmap_conductor(mi, size):
    env = {"type": "envmap", "bitmap": mi.Bitmap(_texture(64, 128, kind="sky"))}
    return _base(mi, size, floor=_floor(mi, {"type": "roughconductor", "material": "Cu", "alpha": 0.3}),
                 ball=_sphere((0, -0.4, 0), 0.6, {"type": "conductor", "material": "Al"}), env=env)


def _small_sphere_light(mi, size):
    light = {"type": "sphere", "center": [0.8, 1.2, 0.5], "radius": 0.08,
             "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [150.0] * 3}}}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, _diffuse((0.5, 0.5, 0.8))), light=light)


def _textured_diffuse(mi, size):
    tex = {"type": "diffuse", "reflectance": _bitmap(mi, _texture(64, 64, kind="checker"))}
    return _base(mi, size, floor=_floor(mi, tex), ball=_sphere((0, -0.4, 0), 0.6, tex), light=_area_rect(mi, 2.5, 0.8, (5.0, 5.0, 5.0)))


def _ply_path() -> Path:
    """An ASCII PLY icosphere-like grid with per-vertex colours, written once beside the cache."""
    p = Path(__file__).resolve().parent / "out" / "suite" / "vertex_colors.ply"
    if p.exists():
        return p
    p.parent.mkdir(parents=True, exist_ok=True)
    n = 12
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    pos = np.stack([2 * u - 1, 0.3 * np.sin(4 * u) * np.cos(3 * v), 2 * v - 1], axis=-1).reshape(-1, 3)
    col = 0.1 + 0.8 * np.stack([u, v, 1 - u], axis=-1).reshape(-1, 3)
    faces = [(i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j) for i in range(n - 1) for j in range(n - 1)]
    lines = ["ply", "format ascii 1.0", f"element vertex {n * n}", "property float x", "property float y", "property float z",
             "property float r", "property float g", "property float b", f"element face {2 * len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    lines += [f"{a:.6f} {b:.6f} {c:.6f} {r:.4f} {g:.4f} {bb:.4f}" for (a, b, c), (r, g, bb) in zip(pos, col)]
    for a, b, c, d in faces:
        lines += [f"3 {a} {c} {b}", f"3 {a} {d} {c}"]
    p.write_text("\n".join(lines) + "\n")
    return p


def _vertex_colors(mi, size):
    mesh = {"type": "ply", "filename": str(_ply_path()), "to_world": _T(mi).translate([0, -0.6, 0]),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "vertex_color"}}}
    return _base(mi, size, mesh=mesh, light=_area_rect(mi, 2.5, 0.8, (5.0, 5.0, 5.0)))


def _principled(mi, size):
    bsdf = {"type": "principled", "base_color": {"type": "rgb", "value": [0.6, 0.4, 0.9]}, "roughness": 0.3, "metallic": 0.4,
            "spec_tint": 0.2, "clearcoat": 0.5}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, bsdf),
                 light={"type": "point", "position": [1.5, 2.0, 1.5], "intensity": {"type": "rgb", "value": [10.0] * 3}},
                 env={"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.2, 0.2]}})


def _plastic_point_direct(mi, size):
    bsdf = {"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": [0.1, 0.6, 0.2]}}
    return _base(mi, size, floor=_floor(mi), ball=_sphere((0, -0.4, 0), 0.6, bsdf),
                 light={"type": "point", "position": [0.5, 2.0, 2.0], "intensity": {"type": "rgb", "value": [10.0] * 3}})


SCENES: dict[str, Scene] = {s.name: s for s in (
    Scene("point_diffuse", _point_diffuse, max_depth=4, depth_cut=2, what="point light, diffuse sphere and floor"),
    Scene("point_roughplastic", _point_roughplastic, max_depth=4, depth_cut=2, what="point light, rough plastic (Beckmann 0.1)"),
    Scene("point_sharp_plastic", _point_sharp_plastic, max_depth=4, depth_cut=2, what="point light, rough plastic (Beckmann 0.03) floor and sphere"),
    Scene("point_glossy_floor", _point_glossy_floor, size=64, max_depth=4, depth_cut=2, what="point light, rough silver floor, GGX plastic, 64x64"),
    Scene("area_roughplastic", _area_roughplastic, max_depth=4, depth_cut=2, what="area light, rough plastic (GGX 0.05)"),
    Scene("cbox", _cbox, max_depth=8, depth_cut=3, what="Mitsuba's Cornell box"),
    Scene("cbox_64", _cbox, size=64, max_depth=8, depth_cut=3, what="Cornell box 64x64"),
    Scene("cbox_glass", _cbox_glass, max_depth=8, depth_cut=3, what="Cornell box, glass sphere (caustic)"),
    Scene("cbox_roughglass", _cbox_roughglass, max_depth=8, depth_cut=3, what="Cornell box, rough dielectric sphere"),
    Scene("textured_emitter", _textured_emitter, max_depth=3, what="bitmap-textured area light seen directly"),
    Scene("projector", _projector, max_depth=3, depth_cut=2, what="projector emitter with a checker bitmap"),
    Scene("constant_emitter", _constant_emitter_seen, max_depth=3, what="constant emitter seen directly (deterministic pixels)"),
    Scene("constant_env_wall", _constant_env_wall, max_depth=3, what="diffuse wall under a constant environment"),
    Scene("ortho", _ortho, max_depth=4, depth_cut=2, what="orthographic sensor, area light"),
    Scene("large_1spp", _large_1spp, size=224, max_depth=2, what="224x224 at 1 spp (silhouettes)"),
    Scene("medium", _medium, integrator="volpath", max_depth=8, depth_cut=2, what="homogeneous medium cube (volpath)"),
    Scene("spot", _spot, max_depth=4, depth_cut=2, what="spot light on a diffuse floor"),
    Scene("directional_gold", _directional_glossy, max_depth=4, depth_cut=2, what="directional light, rough gold sphere"),
    Scene("envmap_diffuse", _envmap_diffuse, max_depth=4, depth_cut=2, what="bitmap environment map, diffuse"),
    Scene("envmap_conductor", _envmap_conductor, max_depth=4, depth_cut=2, what="environment map, smooth and rough conductors"),
    Scene("small_sphere_light", _small_sphere_light, max_depth=4, depth_cut=2, what="small bright sphere light"),
    Scene("textured_diffuse", _textured_diffuse, max_depth=4, depth_cut=2, what="checker-textured diffuse under an area light"),
    Scene("vertex_colors", _vertex_colors, max_depth=3, what="PLY mesh with per-vertex colours"),
    Scene("principled", _principled, max_depth=4, depth_cut=2, what="principled BSDF, point light and ambient"),
    Scene("plastic_point", _plastic_point_direct, max_depth=3, depth_cut=2, what="smooth plastic under a point light"),
)}


if __name__ == "__main__":
    for s in SCENES.values():
        print(f"{s.name:20s} {s.size}x{s.size} {spp_for(s.size):3d} spp x {RUNS}  {s.integrator}/{s.max_depth}  {s.what}")
