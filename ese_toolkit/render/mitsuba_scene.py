"""Mitsuba 3 scenes for :func:`ese_toolkit.render.mitsuba.render_mitsuba`: the variant, the scene, the edits.

Which variant renders here (``llvm_ad_rgb`` is probed in a subprocess: an
old libLLVM aborts the process), the built-in Cornell box or a scene XML
with our integrator, film size and reconstruction filter, and Mitsuba's
logger kept to warnings. Mitsuba is imported lazily.

References
----------
.. [1] W. Jakob et al. Mitsuba 3 renderer, https://mitsuba-renderer.org, 2022.
"""

from __future__ import annotations

import functools
import logging
import subprocess
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError, MissingDependencyError

__all__ = [
    "INTEGRATORS",
    "RFILTERS",
    "DEFAULT_SIZE",
    "BLOCK",
    "mitsuba_available",
    "default_variant",
    "import_mitsuba",
    "llvm_works",
    "integrator_dict",
    "cbox_dict",
    "edit_xml",
    "load_scene",
    "quiet_logger",
]

_log = logging.getLogger("ese_toolkit.render.mitsuba")

#: Integrators offered; all are unbiased for the same ``max_depth`` (``direct`` is one bounce).
INTEGRATORS = ("path", "ptracer", "volpath", "direct")
#: ``box``: one pixel per sample (independent pixels); ``scene``: keep the scene's filter.
RFILTERS = ("box", "scene")
#: Film size of the built-in Cornell box when no width/height is given.
DEFAULT_SIZE = 64

INSTALL = "Mitsuba 3 is not installed; install it with: pip install 'ese-toolkit[mitsuba]'"
#: Mitsuba's scalar block size (``MI_BLOCK_SIZE``).
BLOCK = 32  # Mitsuba's scalar block size (MIBLOCK_SIZE)
PROBE = (
    "import mitsuba as mi, drjit as dr\n"
    "mi.set_variant('llvm_ad_rgb')\n"
    "d = mi.cornell_box()\n"
    "d['sensor']['film']['width'] = d['sensor']['film']['height'] = 4\n"
    "img = mi.render(mi.load_dict(d), spp=1)\n"
    "dr.eval(img); print(float(dr.mean(img.array)[0]) >= 0)\n"
)


def import_mitsuba() -> Any:
    """The ``mitsuba`` module, or :class:`~ese_toolkit.errors.MissingDependencyError` with the install line."""
    try:
        import mitsuba
    except ImportError:
        raise MissingDependencyError(INSTALL) from None
    return mitsuba


def mitsuba_available() -> bool:
    """Whether the ``mitsuba`` package can be imported."""
    try:
        import_mitsuba()
    except MissingDependencyError:
        return False
    return True


@functools.lru_cache(maxsize=1)
def llvm_works() -> bool:
    # LLVM failures abort the process ("LLVM ERROR: Cannot select ..." with an
    # old libLLVM), so the probe renders a 4 x 4 image in a subprocess.
    try:
        r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.SubprocessError) as exc:
        _log.debug("llvm_ad_rgb probe could not run (%s); using scalar_rgb", exc)
        return False
    ok = r.returncode == 0 and r.stdout.strip().endswith("True")
    if not ok:
        tail = (r.stderr.strip().splitlines() or ["no output"])[0]
        _log.debug("llvm_ad_rgb is unusable here (%s); using scalar_rgb", tail[:200])
    return ok


def default_variant() -> str:
    """``llvm_ad_rgb`` when it is compiled in and renders here, else ``scalar_rgb``."""
    mi = import_mitsuba()
    if "llvm_ad_rgb" in mi.variants() and llvm_works():
        return "llvm_ad_rgb"
    return "scalar_rgb"


# --------------------------------------------------------------------------- scene building


def integrator_dict(integrator: str, max_depth: int) -> dict[str, Any]:
    """Mitsuba's dict of one of :data:`INTEGRATORS` (``direct`` has no depth)."""
    d: dict[str, Any] = {"type": integrator}
    if integrator != "direct":
        d["max_depth"] = int(max_depth)
    return d


def cbox_dict(mi: Any, *, integrator: str, max_depth: int, width: int, height: int, rfilter: str) -> dict[str, Any]:
    """The built-in Cornell box with our integrator, film size and filter."""
    d = mi.cornell_box()
    film = d["sensor"]["film"]
    film["width"], film["height"] = int(width), int(height)
    if rfilter == "box":
        film["rfilter"] = {"type": "box"}
    d["integrator"] = integrator_dict(integrator, max_depth)
    return d


def edit_xml(path: Path, *, integrator: str, max_depth: int, width: int | None, height: int | None, rfilter: str) -> str:
    """The scene XML with our integrator, film size and filter."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"cannot read the scene {path}: {exc}") from None
    if root.tag != "scene":
        raise InputError(f"{path} is not a Mitsuba scene (root element <{root.tag}>, expected <scene>)")
    for old in root.findall("integrator"):
        root.remove(old)
    integ = ET.Element("integrator", {"type": integrator})
    if integrator != "direct":
        ET.SubElement(integ, "integer", {"name": "max_depth", "value": str(int(max_depth))})
    root.insert(0, integ)
    sensor = root.find("sensor")
    if sensor is None:
        raise InputError(f"{path} has no <sensor>; add a camera to the scene")
    film = sensor.find("film")
    if film is None:
        film = ET.SubElement(sensor, "film", {"type": "hdrfilm"})
    for name, value in (("width", width), ("height", height)):
        if value is None:
            continue
        for el in [e for e in film if e.get("name") == name]:
            film.remove(el)
        ET.SubElement(film, "integer", {"name": name, "value": str(int(value))})
    if rfilter == "box":
        for el in film.findall("rfilter"):
            film.remove(el)
        ET.SubElement(film, "rfilter", {"type": "box"})
    return ET.tostring(root, encoding="unicode")


def load_scene(mi: Any, spec: dict[str, Any]) -> Any:
    """The Mitsuba scene of ``spec`` (``scene``: ``"cbox"`` or an XML path; the edits of :func:`edit_xml`)."""
    edits = {k: spec[k] for k in ("integrator", "max_depth", "width", "height", "rfilter")}
    if spec["scene"] == "cbox":
        return mi.load_dict(cbox_dict(mi, **edits))
    path = Path(spec["scene"])
    text = edit_xml(path, **edits)
    resolver = mi.file_resolver() if hasattr(mi, "file_resolver") else mi.Thread.thread().file_resolver()
    resolver.prepend(str(path.resolve().parent))
    return mi.load_string(text)



def quiet_logger(mi: Any) -> None:
    """Keep Mitsuba's warnings on stderr but drop its own progress bars (ours are shown instead)."""

    class _Appender(mi.Appender):
        def append(self, level: Any, text: str) -> None:
            if level >= mi.LogLevel.Warn:
                print(text, file=sys.stderr)

        def log_progress(self, *args: Any) -> None:
            pass

    logger = mi.logger() if hasattr(mi, "logger") else mi.Thread.thread().logger()
    logger.clear_appenders()
    logger.add_appender(_Appender())
    logger.set_log_level(mi.LogLevel.Warn)
