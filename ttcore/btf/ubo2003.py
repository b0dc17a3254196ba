"""Read and write BTFs in the Bonn UBO2003 layout (a zip file or the unpacked folder).

A UBO2003 material is 81 x 81 = 6561 8-bit RGB images, one per (view, light)
pair of the Bonn 81-direction sampling (:func:`~ttcore.btf.bonn81`), named::

    <any folders>/tvTTT_pvPPP/NNNNN tlTTT plPPP tvTTT pvPPP.jpg   (the real archives)
    <any folders>/tlTTT plPPP tvTTT pvPPP.jpg                     (btf-extractor's naming)

with light (tl, pl) and view (tv, pv) polar angles in integer degrees. The
reader takes the angles from the file name (extensions ``.jpg``, ``.jpeg`` and
``.png`` in any case), requires each angle pair to be a Bonn sample and places
the image at its (view, light) index. The running number ``NNNNN``, when
present, must be ``81 x light index + view index`` (as on the real files).

Rules (all violations raise :class:`~ttcore.btf.errors.BTFFormatError`):

* Entries whose names escape the source (absolute paths, ``..``, drive letters;
  in a folder, links pointing outside it) make the whole source refused.
* Entries that are not images (other extensions) are never opened; they are
  skipped with a logged warning, as are archiver junk (``__MACOSX``, dot files).
* Image names that do not follow the pattern, disagree with their
  ``tvTTT_pvPPP`` folder, give an angle that is not a Bonn sample or a running
  number that is not the one of their angles are *unparseable*; (view, light)
  pairs without an image are *missing*, pairs with several are *duplicated*.
  One error lists all of them.
* Every image must decode cleanly (a truncated JPEG is an error) with the size
  of the first one and 3 channels; entries that are not regular files are
  refused, and zip members beyond the decompression budget are refused before
  anything is decompressed (see :mod:`ttcore.btf._stack`).

Images are decoded with OpenImageIO (RGB order) in parallel threads straight
into the result array, after the crop and stride are applied. The converted
array is cached (see :mod:`ttcore.btf.cache`): a second open maps the cached
file and returns in milliseconds.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from typing import Literal

import numpy as np

from ..progress import ProgressCallback, report
from . import _stack
from .dataset import BTF
from .directions import Directions, bonn81
from .errors import BTFFormatError

__all__ = ["IMAGE_SUFFIXES", "read_ubo2003", "running_number", "save_ubo2003", "ubo_name"]

log = logging.getLogger(__name__)

#: File extensions (lower case) the reader decodes.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
READER = "ubo2003"
_NAME = re.compile(r"^(?:(\d{1,9})\s+)?tl(\d{1,3})\s+pl(\d{1,3})\s+tv(\d{1,3})\s+pv(\d{1,3})"
                   r"\.(?:jpe?g|png)$", re.IGNORECASE)
_FOLDER = re.compile(r"^tv(\d{1,3})_pv(\d{1,3})$", re.IGNORECASE)
#: Largest angular distance (degrees) between a parsed angle pair and its Bonn sample.
ANGLE_TOLERANCE = 0.5


def ubo_name(view: tuple[float, float], light: tuple[float, float], number: int | None,
             ext: str = "jpg") -> str:
    """The UBO2003 relative name ``tvTTT_pvPPP/NNNNN tlTTT plPPP tvTTT pvPPP.ext``.

    ``number`` ``None`` leaves the running number out (``tvTTT_pvPPP/tlTTT plPPP
    tvTTT pvPPP.ext``, the naming btf-extractor documents).
    """
    tv, pv = (int(round(a)) for a in view)
    tl, pl = (int(round(a)) for a in light)
    prefix = "" if number is None else f"{number:05d} "
    return (f"tv{tv:03d}_pv{pv:03d}/{prefix}tl{tl:03d} pl{pl:03d} "
            f"tv{tv:03d} pv{pv:03d}.{ext}")


def running_number(view: int, light: int, count: int = 81) -> int:
    """The ``NNNNN`` of a UBO2003 name: ``count x light index + view index``."""
    return count * light + view


def _vectors(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    t, p = np.radians(theta), np.radians(phi)
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=1)


def index_names(names: Sequence[str], source: object,
                directions: Directions | None = None) -> dict[tuple[int, int], str]:
    """Map UBO2003 image names to their (view, light) indices, checking completeness.

    Parameters
    ----------
    names
        Relative POSIX names of all files in the source.
    source
        For error messages.
    directions
        The sampling (default: the Bonn 81 directions, for views and lights).

    Raises
    ------
    BTFFormatError
        Listing the unparseable, missing and duplicated images.
    """
    dirs = directions if directions is not None else bonn81()
    images, parsed, numbers = [], [], []
    unparseable: list[str] = []
    skipped: list[str] = []
    for name in names:
        if _stack.is_hidden(name):
            continue
        if PurePosixPath(name).suffix.lower() not in IMAGE_SUFFIXES:
            skipped.append(name)
            continue
        p = PurePosixPath(name)
        m = _NAME.match(p.name)
        if m is None:
            unparseable.append(name)
            continue
        tl, pl, tv, pv = (int(g) for g in m.groups()[1:])
        folder = _FOLDER.match(p.parent.name)
        if folder is not None and (int(folder[1]), int(folder[2])) != (tv, pv):
            unparseable.append(f"{name} (its folder says a different view)")
            continue
        images.append(name)
        parsed.append((tv, pv, tl, pl))
        numbers.append(None if m[1] is None else int(m[1]))
    if skipped:
        log.warning("%s: skipped %d entries that are not images: %s", source, len(skipped),
                    ", ".join(skipped[:5]) + (" ..." if len(skipped) > 5 else ""))
    if not images and not unparseable:
        raise BTFFormatError(source, "no UBO2003 images found",
                             hint="expected names like "
                                  "'tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg'")
    grid: dict[tuple[int, int], str] = {}
    duplicated: list[str] = []
    if images:
        a = np.asarray(parsed, dtype=np.float64)
        cos_tol = np.cos(np.radians(ANGLE_TOLERANCE))
        idx = []
        for cols in ((0, 1), (2, 3)):
            vec = _vectors(a[:, cols[0]], a[:, cols[1]])
            near = dirs.nearest(vec)
            ok = np.einsum("ij,ij->i", vec, dirs.vectors[near]) >= cos_tol
            idx.append((near, ok))
        (vi, vok), (li, lok) = idx
        firsts: dict[tuple[int, int], str] = {}
        for k, name in enumerate(images):
            if not (vok[k] and lok[k]):
                which = " and ".join(w for w, ok in (("view", vok[k]), ("light", lok[k]))
                                     if not ok)
                unparseable.append(f"{name} ({which} angle is not a sample)")
                continue
            cell = (int(vi[k]), int(li[k]))
            expect = running_number(*cell, len(dirs))
            if numbers[k] is not None and numbers[k] != expect:
                unparseable.append(f"{name} (its number should be {expect:05d}: "
                                   f"{len(dirs)} x light index + view index)")
                continue
            if cell in firsts:
                duplicated.append(f"{name} (same view and light as {firsts[cell]})")
            else:
                firsts[cell] = name
        grid = firsts
    missing = [_pattern(dirs, v, l) for v in range(len(dirs)) for l in range(len(dirs))  # noqa: E741
               if (v, l) not in grid]
    if missing or duplicated or unparseable:
        n = len(dirs) ** 2
        raise BTFFormatError(source, f"not a complete UBO2003 material ({len(grid)} of {n} "
                                     f"images usable)", missing=missing,
                             duplicated=duplicated, unparseable=unparseable,
                             hint="each of the 81 x 81 view/light pairs needs exactly one "
                                  "image named 'tvTTT_pvPPP/NNNNN tlTTT plPPP tvTTT pvPPP.jpg' "
                                  "or 'tlTTT plPPP tvTTT pvPPP.jpg'")
    return grid


def _pattern(dirs: Directions, v: int, l: int) -> str:  # noqa: E741
    """``tvTTT_pvPPP/NNNNN tlTTT plPPP tvTTT pvPPP.*``: the expected name of a missing image."""
    return ubo_name((dirs.theta[v], dirs.phi[v]), (dirs.theta[l], dirs.phi[l]),
                    running_number(v, l, len(dirs)), "*")


def _material_name(path: Path) -> str:
    stem = path.name if path.is_dir() else path.stem
    return stem or "ubo2003"


def read_ubo2003(path: str | os.PathLike[str], crop: _stack.Crop = None,
                 step: int | Sequence[int] | None = None,
                 progress: ProgressCallback | None = None, *, cache: bool = True) -> BTF:
    """Read a UBO2003 material from a zip archive or its unpacked folder.

    Parameters
    ----------
    path
        The ``.zip`` file or the folder (images may sit in any sub-folders).
    crop
        ``None`` (whole images); ``(x, y, width, height)`` in pixels; a pair of
        slices ``(x_slice, y_slice)``; or an int ``n`` for the centred ``n x n``
        window. Only the cropped texels are stored.
    step
        Spatial stride (int or ``(sx, sy)``) applied after the crop.
    progress
        ``progress(fraction, message)``; return ``False`` to cancel.
    cache
        Use and fill the conversion cache (:mod:`ttcore.btf.cache`).

    Returns
    -------
    BTF
        ``uint8`` data ``(X, Y, 3, 81, 81)``, encoding ``"srgb8"``, Bonn directions.
        From the cache the array is a read-only memory map.

    Raises
    ------
    BTFFormatError
        For unreadable, incomplete, inconsistent or hostile sources (see the module docs).
    FileNotFoundError
        If ``path`` does not exist.
    ttcore.Cancelled
        If ``progress`` asked to stop; nothing is cached then.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no UBO2003 material at {p}")

    def build(key: str | None) -> BTF:
        report(progress, 0.0, f"listing {p.name}")
        with _stack.Source(p) as src:
            src.check_not_hostile()
            grid = index_names(src.names, p)
            src.check_members(grid.values())
            info = _stack.probe(src, grid[(0, 0)])
            if info.channels != 3:
                raise BTFFormatError(p, f"{grid[(0, 0)]!r} has {info.channels} channels, "
                                        f"UBO2003 images are RGB (3)")
            region = _stack.make_region(crop, step, info.width, info.height)
            dirs = bonn81()
            btf = _stack.read_grid(
                src, grid, key, _stack.Decoding(region, info, 3, "uint8"), np.uint8,
                views=dirs, lights=dirs, encoding="srgb8", name=_material_name(p),
                reader=READER, kind="UBO2003 material", label=p.name, progress=progress,
                provenance={"image_size": [info.width, info.height]})
        report(progress, 1.0, f"loaded {p.name}")
        return btf

    return _stack.open_cached(READER, p, crop, step, progress, cache, build)


def save_ubo2003(btf: BTF, path: str | os.PathLike[str], quality: int = 95,
                 format: Literal["jpg", "png"] = "jpg",
                 progress: ProgressCallback | None = None, *, numbered: bool = True) -> Path:
    """Write ``btf`` in the UBO2003 layout: a zip file (``*.zip``) or a folder.

    Parameters
    ----------
    btf
        A BTF over the Bonn 81 directions (views and lights) with 3 channels,
        ``uint8`` or ``srgb8`` floats (rounded and clipped to 0..255).
    path
        Ends in ``.zip``: a zip archive (images stored uncompressed under a top
        folder named after the archive), replaced atomically. Otherwise a folder,
        which must not exist or be empty; it appears complete or not at all.
    quality
        JPEG quality 1..100 (ignored for PNG).
    format
        ``"jpg"`` (lossy, what UBO2003 ships) or ``"png"`` (lossless: exact round trip).
    progress
        ``progress(fraction, message)``; return ``False`` to cancel (nothing is left).
    numbered
        Start each name with the running number ``NNNNN`` (81 x light index + view
        index) as the real archives do; ``False`` gives ``tlTTT plPPP tvTTT pvPPP.jpg``.

    Returns
    -------
    pathlib.Path
        The written zip file or folder.
    """
    if format not in ("jpg", "png"):
        raise ValueError(f"format must be 'jpg' or 'png', got {format!r}")
    if not 1 <= int(quality) <= 100:
        raise ValueError(f"quality must be 1..100, got {quality}")
    dirs = bonn81()
    if btf.views != dirs or btf.lights != dirs:
        raise ValueError(f"the UBO2003 layout needs the 81 Bonn directions for views and "
                         f"lights; this BTF has {len(btf.views)} views and {len(btf.lights)} "
                         f"lights (save other direction sets as an image stack)")
    if btf.shape[2] != 3:
        raise ValueError(f"the UBO2003 layout stores RGB images; this BTF has "
                         f"{btf.shape[2]} channels")
    if btf.encoding != "srgb8":
        raise ValueError("the UBO2003 layout stores 8-bit gamma-encoded images; this BTF is "
                         "linear (save it as an EXR image stack instead)")
    dirs_theta, dirs_phi = dirs.theta, dirs.phi
    L = len(dirs)
    items = []
    for v in range(L):
        for l in range(L):  # noqa: E741
            name = ubo_name((dirs_theta[v], dirs_phi[v]), (dirs_theta[l], dirs_phi[l]),
                            running_number(v, l, L) if numbered else None, format)
            items.append((name, v, l))
    target = Path(path)
    as_zip = target.suffix.lower() == ".zip"
    return _stack.write_images(btf, items, target, zip_top=target.stem if as_zip else None,
                               quality=quality, progress=progress)


