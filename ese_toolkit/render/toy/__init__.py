r"""The toy integrator: a 2D scene with an exact reference, rendered in C.

Every pixel of the toy image is an integral over a four-dimensional *primary
sample space* ``(x, y, u1, u2)`` in ``[0, 1)^4``: ``x, y`` are the position in
the image (``x`` to the right over the width, ``y`` down over the height) and
``u1, u2`` are the "integration variables" a path tracer would spend on
bounces. Pixel ``(i, j)`` of a ``W x H`` image covers
``x in [i/W, (i+1)/W)``, ``y in [j/H, (j+1)/H)`` and its value in channel
``c`` (R, G, B) is the box-filtered integral

.. math::

    I_c(i, j) = W H \int_{\text{pixel}} \int_0^1 \int_0^1
                f_c(x, y, u_1, u_2) \, du_1 \, du_2 \, dx \, dy .

The integrand is a smooth diffuse term plus a caustic:

.. math::

    f_c = \underbrace{D_c(x, y) \, 2 u_2}_{\text{diffuse}}
        + \underbrace{k_c \, (\beta + G_s(x, y)) \, L(u_1)}_{\text{caustic}}

- Diffuse light ``D_c(x, y) = a_c + g_c (1 - y) + h_c G_l(x, y)``: ambient,
  a sky gradient that is brighter at the top, and a soft lamp
  ``G_l = exp(-((x - x_l)^2 + (y - y_l)^2) / (2 sigma_l^2))``. The factor
  ``2 u2`` (mean 1) plays a cosine-weighted bounce, so the diffuse part is
  noisy too.
- The caustic: a narrow, bright, elongated spot
  ``G_s = exp(-(x - x_s)^2 / (2 sigma_x^2) - (y - y_s)^2 / (2 sigma_y^2))``
  on a faint floor ``beta`` that covers the whole image, both multiplied by a
  narrow lobe in ``u1``, the truncated Cauchy density

  .. math::

      L(u) = \frac{s / Z}{(u - c)^2 + s^2}, \qquad
      Z = \arctan\frac{1 - c}{s} + \arctan\frac{c}{s},

  with ``\int_0^1 L = 1`` exactly. With ``s = 0.002`` uniform sampling lands in
  the lobe's core (values up to ``1 / (pi s) ~ 160``) about once in 250
  samples: these are the fireflies of a path tracer that finds a caustic by
  chance, and they make the per-render MSE heavy tailed.

Because every term is separable in ``x`` and ``y`` and integrates in closed
form over a box, the reference is exact (no rendering):

.. math::

    I_c(i, j) = a_c + g_c \Bigl(1 - \frac{j + 1/2}{H}\Bigr)
              + h_c \, B_{x}(i; x_l, \sigma_l) B_{y}(j; y_l, \sigma_l)
              + k_c \bigl(\beta + B_{x}(i; x_s, \sigma_x) B_{y}(j; y_s, \sigma_y)\bigr)

where ``B`` is the box average of a 1D Gaussian over the pixel's interval
``[t0, t1)``:
``sigma sqrt(pi/2) (erf((t1 - mu)/(sqrt(2) sigma)) - erf((t0 - mu)/(sqrt(2) sigma))) / (t1 - t0)``.
The constants are in :data:`SCENE`.

Algorithms (:data:`ALGORITHMS`):

- ``pt``: Monte Carlo with uniform samples: per pixel and sample, ``x, y``
  jittered in the pixel and ``u1, u2`` uniform; the estimate is ``f``.
  Unbiased, independent pixels, flat error spectrum, fireflies.
- ``is``: as ``pt``, but ``u1`` is importance sampled from a wider truncated
  Cauchy lobe (width ``is_width = 3 s``) around ``c``; the caustic term is
  weighted by ``L(u1) / p(u1)``, which stays in ``[1/3, 3]``. The diffuse term
  does not depend on ``u1``, so it is unchanged. Unbiased, and strictly
  lower variance than ``pt`` in every pixel.
- ``mcmc``: primary-sample-space Metropolis light transport (PSSMLT,
  Kelemen et al. 2002) over the *whole* image: the state is
  ``(x, y, u1, u2)``, the target is the luminance ``F = Y(f)``. First an
  independent estimate ``b`` of the image integral ``\int F`` is made from
  ``W H`` uniform samples; each Markov chain starts at one of them, chosen
  proportionally to ``F``. Proposals are large steps (all four coordinates
  uniform, probability ``p_large``) or small steps (each coordinate moved by
  ``+-s2 exp(-ln(s2/s1) xi)``, wrapped around). Proposed and current states
  are both splatted, weighted by the acceptance ``a`` and ``1 - a``, with
  weight ``b / (spp F)`` per unit of ``f``. There are ``W H spp`` mutations
  in total, over ``round(W H / chain_pixels)`` chains. Consistent but biased
  for finite budgets (through ``b``), and its error is correlated across
  pixels (more power at low frequencies).
- ``pt-clamp``: ``pt`` with every sample's channel value clamped at
  ``clamp``: fewer fireflies, but biased low wherever the caustic is. It
  exists to show that the bias gate catches it.

Random numbers come from a counter-based hash (splitmix64 of the seed, the
stream and the coordinate): ``pt``, ``is`` and ``pt-clamp`` use one stream
per (pixel, sample), ``mcmc`` one per chain. An image therefore depends only
on (algorithm, width, height, spp, seed); the same seed gives ``pt``, ``is``
and ``pt-clamp`` common random numbers. :func:`render_folder` derives the
seed of run ``k`` with :func:`run_seed`, so folders rendered with seeds 0
and 1 share no run.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019.
.. [2] C. Kelemen, L. Szirmay-Kalos, G. Antal, F. Csonka. A Simple and Robust
   Mutation Strategy for the Metropolis Light Transport Algorithm.
   Computer Graphics Forum 21(3), Eurographics 2002.
.. [3] G. Steele, D. Lea, C. Flood. Fast Splittable Pseudorandom Number
   Generators (splitmix64). OOPSLA 2014.

Examples
--------
>>> img = render("pt", width=8, height=4, spp=2, seed=1)
>>> img.shape, img.dtype.name
((4, 8, 3), 'float64')
>>> ref = reference(8, 4)
>>> bool((ref > 0).all())
True
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable, Mapping
from os import PathLike
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..._progress import progress_bar
from ..._validate import check_choice, check_positive_int
from ...errors import InputError

__all__ = [
    "ALGORITHMS",
    "SCENE",
    "render",
    "reference",
    "render_folder",
    "run_seed",
    "render_file_name",
]

#: Algorithm name -> one-line description (the order gives the C kernel id).
ALGORITHMS: Mapping[str, str] = MappingProxyType(
    {
        "pt": "Monte Carlo, uniform samples (a path tracer): unbiased, independent pixels, fireflies from the caustic.",
        "is": "Monte Carlo, importance samples the caustic lobe: unbiased, strictly lower variance than pt.",
        "mcmc": "Metropolis-Hastings over the whole image (PSSMLT): consistent, error correlated across pixels.",
        "pt-clamp": "pt with every sample clamped: fewer fireflies but biased (for the bias gate).",
    }
)

#: Scene constants (see the module docstring for the formulas).
SCENE: Mapping[str, Any] = MappingProxyType(
    {
        "ambient": (0.10, 0.12, 0.16),  # a_c
        "gradient": (0.10, 0.22, 0.45),  # g_c, times (1 - y)
        "lamp": (0.90, 0.70, 0.45),  # h_c
        "lamp_x": 0.30,
        "lamp_y": 0.35,
        "lamp_sigma": 0.20,
        "caustic": (1.00, 0.78, 0.35),  # k_c
        "wash": 0.05,  # beta
        "spot_x": 0.64,
        "spot_y": 0.70,
        "spot_sigma_x": 0.07,
        "spot_sigma_y": 0.025,
        "lobe_center": 0.5,  # c
        "lobe_width": 0.002,  # s
        "is_width": 0.006,  # width of the lobe `is` samples u1 from
        "clamp": 3.0,  # pt-clamp: per-sample, per-channel maximum
        "p_large": 0.25,  # mcmc: large-step probability
        "s1": 1.0 / 1024.0,  # mcmc: smallest small step
        "s2": 1.0 / 64.0,  # mcmc: largest small step in u1, u2
        "s2_image": 1.0 / 16.0,  # mcmc: largest small step in x, y
        "chain_pixels": 1024.0,  # mcmc: pixels per chain
    }
)

# Order of the float64 parameter buffer of the C kernels (enum in _toy.c).
_PARAM_NAMES = (
    ("ambient", 3),
    ("gradient", 3),
    ("lamp", 3),
    ("lamp_x", 1),
    ("lamp_y", 1),
    ("lamp_sigma", 1),
    ("caustic", 3),
    ("wash", 1),
    ("spot_x", 1),
    ("spot_y", 1),
    ("spot_sigma_x", 1),
    ("spot_sigma_y", 1),
    ("lobe_center", 1),
    ("lobe_width", 1),
    ("is_width", 1),
    ("clamp", 1),
    ("p_large", 1),
    ("s1", 1),
    ("s2", 1),
    ("s2_image", 1),
    ("chain_pixels", 1),
)

_SEED_LIMIT = 2**64
_NAME_PATTERN = re.compile(r"^(?:%s)_\d{4,}\.(?:exr|json)$" % "|".join(re.escape(a) for a in ALGORITHMS))


def _pack(scene: Mapping[str, Any]) -> np.ndarray:
    values: list[float] = []
    for name, size in _PARAM_NAMES:
        v = scene[name]
        values.extend(float(x) for x in (v if size > 1 else (v,)))
    return np.asarray(values, dtype=np.float64)


_PARAMS = _pack(SCENE)


def _kernels() -> Any:
    try:
        from . import _toy
    except ImportError as exc:  # pragma: no cover - a broken install
        from ...errors import MissingDependencyError

        raise MissingDependencyError(
            "the toy integrator's C extension is not built; reinstall with `pip install -e .` "
            f"(needs a C compiler) ({exc})"
        ) from None
    return _toy


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < _SEED_LIMIT:
        raise InputError(f"seed must be an integer in [0, 2**64); got {seed!r}")
    return int(seed)


def render(algorithm: str, *, width: int, height: int, spp: int, seed: int) -> np.ndarray:
    """Render one image of the toy scene.

    Parameters
    ----------
    algorithm
        A name from :data:`ALGORITHMS`: ``"pt"``, ``"is"``, ``"mcmc"`` or ``"pt-clamp"``.
    width, height
        Image size in pixels.
    spp
        Samples per pixel (for ``mcmc``: mutations per pixel, ``W H spp`` in total).
    seed
        Any integer in ``[0, 2**64)``; the image is a deterministic function of it.

    Returns
    -------
    numpy.ndarray
        ``height x width x 3`` float64, linear RGB.

    Examples
    --------
    >>> a = render("is", width=4, height=3, spp=1, seed=7)
    >>> b = render("is", width=4, height=3, spp=1, seed=7)
    >>> a.shape, bool((a == b).all())
    ((3, 4, 3), True)
    """
    check_choice("algorithm", algorithm, ALGORITHMS)
    w = check_positive_int("width", width)
    h = check_positive_int("height", height)
    n = check_positive_int("spp", spp)
    s = _check_seed(seed)
    out = np.empty((h, w, 3), dtype=np.float64)
    _kernels().render(out, list(ALGORITHMS).index(algorithm), w, h, n, s, _PARAMS)
    return out


def _box_gaussian(n: int, mu: float, sigma: float) -> np.ndarray:
    """Average of ``exp(-(t - mu)^2 / (2 sigma^2))`` over each of ``n`` equal cells of [0, 1]."""
    edges = np.arange(n + 1) / n
    k = 1.0 / (math.sqrt(2.0) * sigma)
    e = np.array([math.erf((t - mu) * k) for t in edges])
    return sigma * math.sqrt(math.pi / 2.0) * np.diff(e) * n


def reference(width: int, height: int) -> np.ndarray:
    """The exact image of the toy scene, in closed form (see the module docstring).

    Parameters
    ----------
    width, height
        Image size in pixels.

    Returns
    -------
    numpy.ndarray
        ``height x width x 3`` float64.

    Examples
    --------
    >>> ref = reference(64, 64)
    >>> ref.shape
    (64, 64, 3)
    >>> float(ref[0, 0, 0]) > 0
    True
    """
    w = check_positive_int("width", width)
    h = check_positive_int("height", height)
    sc = SCENE
    ycent = (np.arange(h) + 0.5) / h
    lamp = np.outer(_box_gaussian(h, sc["lamp_y"], sc["lamp_sigma"]), _box_gaussian(w, sc["lamp_x"], sc["lamp_sigma"]))
    spot = np.outer(
        _box_gaussian(h, sc["spot_y"], sc["spot_sigma_y"]), _box_gaussian(w, sc["spot_x"], sc["spot_sigma_x"])
    )
    out = np.empty((h, w, 3), dtype=np.float64)
    for c in range(3):
        out[:, :, c] = (
            sc["ambient"][c]
            + sc["gradient"][c] * (1.0 - ycent)[:, None]
            + sc["lamp"][c] * lamp
            + sc["caustic"][c] * (sc["wash"] + spot)
        )
    return out


def run_seed(seed: int, k: int) -> int:
    """The seed of run ``k`` of a folder rendered with ``seed`` (a hash, so folders never share runs).

    Examples
    --------
    >>> run_seed(0, 1) == run_seed(0, 1) != run_seed(1, 0)
    True
    """
    s = _check_seed(seed)
    r = check_positive_int("k", k, minimum=0)
    state = np.random.SeedSequence([s & 0xFFFFFFFF, s >> 32, r]).generate_state(2, dtype=np.uint32)
    return int(state[0]) | (int(state[1]) << 32)


def render_file_name(algorithm: str, k: int) -> str:
    """File name of run ``k``: ``<algorithm>_<k:04d>.exr``.

    Examples
    --------
    >>> render_file_name("pt", 7)
    'pt_0007.exr'
    """
    return f"{algorithm}_{k:04d}.exr"


def _render_one(task: tuple[str, int, int, int, int, int, str]) -> tuple[int, float]:
    """Render run ``k`` and write its EXR and sidecar; returns (k, seconds)."""
    from ...io import write_exr, write_sidecar

    algorithm, k, width, height, spp, seed, folder = task
    s = run_seed(seed, k)
    t0 = time.perf_counter()
    img = render(algorithm, width=width, height=height, spp=spp, seed=s)
    elapsed = time.perf_counter() - t0
    path = Path(folder) / render_file_name(algorithm, k)
    write_exr(
        path,
        img,
        attributes={"ese_time_s": elapsed, "ese_spp": spp, "ese_algorithm": algorithm, "ese_seed": str(s)},
    )
    write_sidecar(path, time_s=elapsed, spp=spp)
    return k, elapsed


def _prepare(out: Path, *, overwrite: bool) -> list[Path]:
    """Check ``out`` may be written; returns earlier toy renders to replace."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out must be a folder; {out} is a file")
    renders = out / "renders"
    if renders.exists() and not renders.is_dir():
        raise InputError(f"{renders} exists and is not a folder")
    existing = sorted(renders.iterdir()) if renders.is_dir() else []
    ref = out / "reference.exr"
    if (existing or ref.exists()) and not overwrite:
        what = f"{renders} is not empty" if existing else f"{ref} exists"
        raise InputError(f"{what}; choose another output folder or pass overwrite=True (--overwrite) to replace it")
    foreign = [p.name for p in existing if not (p.is_file() and _NAME_PATTERN.match(p.name))]
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise InputError(
            f"{renders} holds files the toy renderer did not write ({shown}); move them away or choose another folder"
        )
    return existing




def render_folder(out: str | PathLike, *, algorithm: str, runs: int, spp: int, width: int, height: int, seed: int = 0,
                  workers: int | None = None, progress: bool = True, overwrite: bool = False) -> Path:
    """Render ``runs`` independent images and write the folder ``ese analyze`` reads as it is.

    Layout::

        out/reference.exr                  the exact reference (closed form)
        out/renders/<algorithm>_0000.exr   run 0 (header: ese_time_s, ese_spp, ese_algorithm, ese_seed)
        out/renders/<algorithm>_0000.json  its sidecar {"time_s": ..., "spp": ...}
        ...

    Parameters
    ----------
    out
        Output folder (created if missing).
    algorithm
        A name from :data:`ALGORITHMS`.
    runs
        Number of independent renders (the proxy algorithm's short renders).
    spp
        Samples per pixel of each render.
    width, height
        Image size in pixels.
    seed
        Base seed; run ``k`` uses :func:`run_seed` ``(seed, k)``.
    workers
        Processes to render with; ``None`` uses all cores, 1 renders in this process.
    progress
        Show a progress bar (only on a terminal).
    overwrite
        Replace an earlier toy folder at ``out`` (its reference and the files in
        ``renders/`` named like toy renders). Without it a non-empty ``renders/``
        or an existing ``reference.exr`` is an error. Files the toy renderer did
        not write are never removed.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    InputError
        Bad arguments, or a folder that may not be written.

    Examples
    --------
    >>> import tempfile, os
    >>> d = render_folder(os.path.join(tempfile.mkdtemp(), "toy"), algorithm="pt", runs=2, spp=1,
    ...                   width=8, height=8, workers=1, progress=False)
    >>> sorted(p.name for p in (d / "renders").iterdir())
    ['pt_0000.exr', 'pt_0000.json', 'pt_0001.exr', 'pt_0001.json']
    """
    check_choice("algorithm", algorithm, ALGORITHMS)
    n_runs, n_spp, w, h = (check_positive_int(k, v) for k, v in (("runs", runs), ("spp", spp), ("width", width), ("height", height)))
    base = _check_seed(seed)
    n_workers = min((os.cpu_count() or 1) if workers is None else check_positive_int("workers", workers), n_runs)
    folder = Path(out)
    renders = _start_folder(folder, w, h, overwrite=overwrite)
    tasks = [(algorithm, k, w, h, n_spp, base, str(renders)) for k in range(n_runs)]
    _render_tasks(tasks, n_workers, label=f"{algorithm} {w}x{h} {n_spp} spp", progress=progress)
    return folder


def _start_folder(folder: Path, w: int, h: int, *, overwrite: bool) -> Path:
    """Make ``folder/renders`` (removing an earlier toy run's files with ``overwrite``) and write the exact reference; returns ``renders``."""
    from ...io import write_exr

    stale = _prepare(folder, overwrite=overwrite)
    renders = folder / "renders"
    renders.mkdir(parents=True, exist_ok=True)
    for p in stale:
        p.unlink()
    write_exr(folder / "reference.exr", reference(w, h), attributes={"ese_reference": "closed form"})
    return renders


def _render_tasks(tasks: list[tuple[Any, ...]], n_workers: int, *, label: str, progress: bool) -> None:
    """Render every task, in this process (one worker) or in a pool, with one progress bar."""
    with progress_bar(progress) as bar:
        job = bar.add_task(label, total=len(tasks))
        if n_workers == 1:
            for t in tasks:
                _render_one(t)
                bar.advance(job)
        else:
            _in_pool(tasks, n_workers, lambda: bar.advance(job))


def _in_pool(tasks: list[tuple[Any, ...]], n_workers: int, done: Callable[[], None]) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: safe with the progress bar's refresh thread, and the same on every OS.
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_render_one, t) for t in tasks]
        for fut in as_completed(futures):
            fut.result()
            done()
