"""Procedural BTF materials that compress like measured ones.

Every material is a tileable height field with per-texel reflectance (diffuse
albedo in several independent colours, a GGX microfacet lobe with Schlick
Fresnel, roughness and anisotropy, translucency), rendered over the Bonn
81 x 81 view and light directions the way UBO2003's gonioreflectometer saw its
samples (:mod:`._render`: parallax and occlusion per view, self-shadowing per
light) and stored the way it stored them (:mod:`._camera`: the camera's
footprint on the surface, area sampling, exposure, sensor noise, gamma, 8 bits,
JPEG). Each material stands in for one of the six UBO2003 materials of the seed
paper's Table 1 (:func:`analogue`) and is calibrated to compress like it
(docs/REALISM.md, :mod:`.calibration`).

Geometry lives in tile units, so a material at 64 texels is (up to sampling)
the 256-texel one seen at a quarter of the resolution, and every field is
periodic so meshes can repeat the texture. Output is deterministic for a given
``(name, size, seed)``; any subset of the direction indices can be rendered on
its own (bit-identical to the same images of the full render) and is cached on
disk (see :mod:`ttcore.btf.cache`).
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..._validate import check_memory
from ...progress import ProgressCallback, report, scaled
from ..cache import cache_dir, load_npy, save_npy
from ..dataset import BTF
from ..directions import Directions, bonn81
from ._camera import CAMERA, Camera, expose, footprint_filter, registration_offset
from ._fields import key
from ._materials import MATERIALS, Tuning
from ._render import Scene
from .calibration import PAPER_NSVD, Analogue, analogue

__all__ = ["CAMERA", "DEFAULT_MATERIAL", "GENERATOR_VERSION", "PAPER_NSVD", "Analogue", "Camera",
           "Tuning", "analogue", "default", "materials", "synthetic"]

log = logging.getLogger(__name__)

#: Bump when the renderer's code changes the rendered values (invalidates cached materials;
#: a change of one material's calibrated tuning changes only its own cache key).
GENERATOR_VERSION = 6

#: The material the app and the CLI open when given nothing.
DEFAULT_MATERIAL = "corduroy"

Indices = int | Sequence[int] | NDArray[np.integer] | slice | None
"""Direction indices: one index, a sequence or array of them, a slice, or ``None`` (all)."""


def materials() -> list[str]:
    """Names of the built-in synthetic materials."""
    return list(MATERIALS)


def _canonical(name: str) -> str:
    k = str(name).strip().lower().replace("-", "_").replace(" ", "_")
    if k not in MATERIALS:
        raise ValueError(f"unknown synthetic material {name!r}; choose one of "
                         f"{', '.join(MATERIALS)}")
    return k


def _indices(sel: Indices, count: int, what: str) -> NDArray[np.intp] | None:
    """Validated direction indices (``None`` = all ``count`` of them, in order)."""
    if sel is None:
        return None
    if isinstance(sel, slice):
        idx = np.arange(count)[sel]
    else:
        raw = np.asarray(sel)
        if raw.size == 0:
            raise ValueError(f"{what} selects no direction")
        if raw.dtype == bool or not np.issubdtype(raw.dtype, np.integer) or raw.ndim > 1:
            raise ValueError(f"{what} must be direction indices (an int, a list of ints or a "
                             f"slice), got {sel!r}")
        idx = raw.reshape(-1).astype(np.intp)
    if idx.size == 0:
        raise ValueError(f"{what} selects no direction")
    if idx.min() < 0 or idx.max() >= count:
        raise ValueError(f"{what} must be indices in 0..{count - 1}, got {sel!r}")
    if np.array_equal(idx, np.arange(count)):
        return None
    return idx


def _generate(name: str, n: int, seed: int, views: NDArray[np.intp] | None = None,
              lights: NDArray[np.intp] | None = None,
              progress: ProgressCallback | None = None, *, camera: Camera = CAMERA,
              tuning: Tuning | None = None, shadows: bool = True, specular: bool = True,
              parallax: bool = True) -> NDArray[np.uint8]:
    """Render material ``name`` at ``n x n`` texels, the given direction indices (no caching).

    ``views``/``lights`` ``None`` mean all 81. ``camera``, ``tuning`` (instead of
    the material's calibrated one) and the switches turn single effects off or
    change them; tests and the calibration use them as controls.
    """
    return _generate_registrations(name, n, seed, [None], views, lights, progress,
                                   camera=camera, tuning=tuning, shadows=shadows,
                                   specular=specular, parallax=parallax)[0]


def _generate_registrations(name: str, n: int, seed: int,
                            registrations: Sequence[float | None],
                            views: NDArray[np.intp] | None = None,
                            lights: NDArray[np.intp] | None = None,
                            progress: ProgressCallback | None = None, *,
                            camera: Camera = CAMERA, tuning: Tuning | None = None,
                            shadows: bool = True, specular: bool = True,
                            parallax: bool = True) -> list[NDArray[np.uint8]]:
    """:func:`_generate` once per sample registration (``Tuning.registration``) in one render.

    The registration only moves each view's image in the camera stage, so the
    surface, its shadows and radiance are rendered once and exposed once per value
    (``None`` = the tuning's own); each result is bit-identical to :func:`_generate`
    with that registration in the tuning. The calibration sweeps it this way.
    """
    if not registrations:
        raise ValueError("registrations must hold at least one value")
    t0 = time.perf_counter()
    dirs = bonn81().vectors
    vidx = np.arange(len(dirs)) if views is None else np.asarray(views)
    lidx = np.arange(len(dirs)) if lights is None else np.asarray(lights)
    surf = MATERIALS[name].surface(n * camera.area_samples, seed, tuning)
    scene = Scene(surf, shadows=shadows, specular=specular)
    exposure = scene.surf.exposure
    cameras = []
    for reg in registrations:
        own = scene.surf.registration if reg is None else float(reg)
        if own < 0:
            raise ValueError(f"a registration must be >= 0 texels, got {reg}")
        # independent offsets: their variances add
        cameras.append(camera if own == 0 else
                       replace(camera, registration=float(np.hypot(camera.registration, own))))
    outs = [np.empty((n, n, 3, len(vidx), len(lidx)), dtype=np.uint8) for _ in cameras]
    nl = len(lidx)
    chunk = max(1, min(nl, 2_000_000 // (scene.n * scene.n)))
    shade_progress = scaled(progress, 0.0, 0.25)
    for k, li in enumerate(lidx):
        report(shade_progress, k / nl, f"{name}: shadows for light {k + 1}/{nl}")
        scene.light_maps(int(li), dirs[li])
    render_progress = scaled(progress, 0.25, 1.0)
    for j, vi in enumerate(vidx):
        report(render_progress, j / len(vidx), f"{name}: rendering view {j + 1}/{len(vidx)}")
        view = scene.view(dirs[vi], parallax)
        transfers = []
        for cam in cameras:
            offset = registration_offset(
                cam, n, int(vi), np.random.default_rng([*key(seed, name, 3001), int(vi)]))
            transfers.append(footprint_filter(cam, scene.n, dirs[vi], offset))
        for k0 in range(0, nl, chunk):
            batch = lidx[k0:k0 + chunk]
            rad = scene.radiance(view, batch, dirs[batch])
            for k, li in enumerate(batch):
                for out, cam, transfer in zip(outs, cameras, transfers, strict=True):
                    rng = np.random.default_rng([*key(seed, name, 3000), int(vi), int(li)])
                    out[:, :, :, j, k0 + k] = expose(rad[..., k], transfer, cam, exposure, rng)
    report(progress, 1.0, f"{name}: done")
    log.info("generated %s at %d texels (seed %d, %d x %d directions, %d registrations) in "
             "%.1f s", name, n, seed, len(vidx), len(lidx), len(cameras),
             time.perf_counter() - t0)
    return outs


def _cache_path(name: str, size: int, seed: int, views: NDArray[np.intp] | None,
                lights: NDArray[np.intp] | None) -> Path:
    # the material's calibrated tuning is part of the key: recalibrating one material
    # (docs/REALISM.md) never lets its old images be taken for the new ones
    tuning = zlib.crc32(repr(MATERIALS[name].tuning).encode())
    stem = f"synthetic-{name}-{size}-s{seed}-v{GENERATOR_VERSION}-t{tuning:08x}"
    if views is not None or lights is not None:
        sel = repr(([] if views is None else views.tolist(),
                    [] if lights is None else lights.tolist()))
        stem += f"-d{zlib.crc32(sel.encode()):08x}"
    return cache_dir() / f"{stem}.npy"


def _load(path: Path, shape: tuple[int, ...]) -> np.ndarray | None:
    data = load_npy(path)
    if data is not None and (data.shape != shape or data.dtype != np.uint8):
        log.warning("cache entry %s has shape %s %s, expected %s uint8; regenerating",
                    path, data.shape, data.dtype, shape)
        return None
    return data


def synthetic(name: str, size: int = 256, seed: int = 0,
              progress: ProgressCallback | None = None, *, views: Indices = None,
              lights: Indices = None, cache: bool = True) -> BTF:
    """A procedural BTF material over the Bonn 81 x 81 directions (or a subset of them).

    Parameters
    ----------
    name
        One of :func:`materials` (case and ``-``/``_`` are forgiven).
    size
        Texels per side (the texture is ``size x size`` and tiles seamlessly);
        256 matches UBO2003. At least 8.
    seed
        Varies the random parts (noise, cell layout, camera noise) of the material.
    progress
        ``progress(fraction, message)``; return ``False`` to cancel.
    views, lights
        Direction indices (0..80 into :func:`~ttcore.btf.bonn81`) to render: an
        int, a sequence of ints or a slice; ``None`` (default) = all 81. Only
        the asked images are rendered, and each is bit-identical to the same
        image of the full material.
    cache
        Reuse and store the result under :func:`ttcore.btf.cache.cache_dir`
        (env ``TTBTF_CACHE_DIR``); a subset is cut from a cached full material
        when there is one. An unreadable or mismatching cache entry is
        regenerated; a cache folder that cannot be written only logs a warning.

    Returns
    -------
    BTF
        ``uint8`` data of shape ``(size, size, 3, V, L)`` (``V``, ``L`` = the
        number of asked views and lights), encoding ``"srgb8"``, direction
        tables of the asked directions (a read-only memory map when it came
        from the cache).

    Raises
    ------
    ValueError
        Unknown name, size below 8, a negative seed or bad direction indices.
    ttcore.Cancelled
        When ``progress`` asked to stop (nothing is written to the cache).
    ttcore.InsufficientMemoryError
        When the result and its work arrays would not fit in memory.
    """
    k = _canonical(name)
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 8:
        raise ValueError(f"size must be an integer >= 8 texels, got {size!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    size, seed = int(size), int(seed)
    dirs = bonn81()
    vidx = _indices(views, len(dirs), "views")
    lidx = _indices(lights, len(dirs), "lights")
    shape = (size, size, 3, len(dirs) if vidx is None else len(vidx),
             len(dirs) if lidx is None else len(lidx))
    path = _cache_path(k, size, seed, vidx, lidx) if cache else None
    data: np.ndarray | None = None
    if path is not None:
        data = _load(path, shape)
        if data is None and (vidx is not None or lidx is not None):
            whole = _load(_cache_path(k, size, seed, None, None), shape[:3] + (81, 81))
            if whole is not None:
                data = np.asarray(whole[:, :, :, slice(None) if vidx is None else vidx]
                                  [:, :, :, :, slice(None) if lidx is None else lidx])
                path = None  # already stored whole: do not store the subset again
        if data is not None:
            report(progress, 1.0, f"{k}: loaded from cache")
    if data is None:
        work = (size * CAMERA.area_samples) ** 2
        nl = shape[4]
        check_memory(int(np.prod(shape)) + work * (4 * 2 * nl + 4 * 80) + 160 * 2**20,
                     f"generating synthetic material {k!r} at {size} x {size} texels")
        data = _generate(k, size, seed, vidx, lidx, progress)
        if path is not None:
            try:
                save_npy(path, data)
            except OSError as exc:
                log.warning("could not cache %s in %s (%s); continuing without cache",
                            k, path.parent, exc)
                path = None
    prov = {"generator": "ttcore.btf.synthetic", "material": k,
            "analogue": analogue(k).name, "size": size, "seed": seed,
            "version": GENERATOR_VERSION, "cache": str(path) if path is not None else None,
            "views": None if vidx is None else vidx.tolist(),
            "lights": None if lidx is None else lidx.tolist()}
    vsel = dirs if vidx is None else dirs.subset(vidx)
    lsel = Directions(dirs.theta, dirs.phi) if lidx is None else dirs.subset(lidx)
    return BTF(data=data, views=vsel, lights=lsel, encoding="srgb8", name=k, provenance=prov)


def default(size: int = 64, progress: ProgressCallback | None = None) -> BTF:
    """The built-in material opened when the user gives no input.

    Corduroy (the first material of the seed paper's Table 1) at 64 x 64 texels:
    80 M values (80 MB as uint8, 1/16 of the paper's 256 x 256) that generate in
    seconds and are cached after the first call, so the first TT compression in
    the app takes seconds rather than minutes.
    """
    return synthetic(DEFAULT_MATERIAL, size=size, progress=progress)

