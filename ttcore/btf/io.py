"""One entry point for every BTF source: :func:`load`.

Dispatch on what ``path`` is:

* a ``.ttbtf`` file: a compressed BTF (hook for :mod:`ttcore.format`, see
  :data:`SUFFIX_LOADERS`);
* a zip archive: a UBO2003 material (:mod:`ttcore.btf.ubo2003`);
* a ``.csv`` / ``.json`` file, or a folder holding ``manifest.json`` or
  ``manifest.csv``: an image stack (:mod:`ttcore.btf.imagestack`);
* any other folder: an unpacked UBO2003 material.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

from ..progress import ProgressCallback
from ._stack import Crop, make_region
from .dataset import BTF
from .errors import BTFFormatError
from .imagestack import find_manifest, read_imagestack
from .ubo2003 import read_ubo2003

__all__ = ["SUFFIX_LOADERS", "Loader", "load"]

Loader = Callable[[Path, Crop, "int | Sequence[int] | None", "ProgressCallback | None"], BTF]
"""``loader(path, crop, step, progress) -> BTF`` for one file type."""


def _load_ttbtf(path: Path, crop: Crop, step: int | Sequence[int] | None,
                progress: ProgressCallback | None) -> BTF:
    """A compressed .ttbtf file decoded to a dense BTF (only the cropped texels)."""
    from ..format import FormatError
    from ..format import load as load_compressed  # ttcore.format builds on this package

    try:
        compressed = load_compressed(path)
    except FormatError as exc:
        raise BTFFormatError(path, str(exc).removeprefix(f"{path}: "),
                             hint="is it a file written by 'ttbtf compress'?") from None
    nx, ny = compressed.shape[:2]
    r = make_region(crop, step, nx, ny)
    return compressed.to_btf(x=slice(r.x0, r.x1, r.sx), y=slice(r.y0, r.y1, r.sy),
                             progress=progress)


#: File suffix (lower case) -> loader, consulted before the built-in readers.
SUFFIX_LOADERS: dict[str, Loader] = {".ttbtf": _load_ttbtf}


def load(path: str | os.PathLike[str], crop: Crop = None,
         step: int | Sequence[int] | None = None, progress: ProgressCallback | None = None,
         *, cache: bool = True) -> BTF:
    """Open any supported BTF source.

    Parameters
    ----------
    path
        A UBO2003 zip or folder, an image-stack folder or manifest, or a file
        type registered in :data:`SUFFIX_LOADERS`.
    crop
        ``None`` (whole images); ``(x, y, width, height)`` in pixels; a pair of
        slices ``(x_slice, y_slice)``; or an int ``n`` for the centred ``n x n``
        window. Only the cropped texels are read into memory.
    step
        Spatial stride (int or ``(sx, sy)``) applied after the crop.
    progress
        ``progress(fraction, message)``; return ``False`` to cancel.
    cache
        Use and fill the conversion cache (``$TTBTF_CACHE_DIR``, default
        ``~/.cache/ttbtf``) so the next open is near-instant.

    Returns
    -------
    BTF

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    BTFFormatError
        If the source is not a supported, complete and safe BTF.
    ttcore.Cancelled
        If ``progress`` asked to stop.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"no BTF source at {p}")
    suffix = p.suffix.lower()
    if p.is_file() and suffix in SUFFIX_LOADERS:
        return SUFFIX_LOADERS[suffix](p, crop, step, progress)
    if p.is_dir():
        if find_manifest(p) is not None:
            return read_imagestack(p, crop, step, progress, cache=cache)
        return read_ubo2003(p, crop, step, progress, cache=cache)
    if suffix in (".csv", ".json"):
        return read_imagestack(p, crop, step, progress, cache=cache)
    if suffix == ".zip" or zipfile.is_zipfile(p):
        return read_ubo2003(p, crop, step, progress, cache=cache)
    raise BTFFormatError(p, "unsupported BTF source",
                         hint="give a UBO2003 .zip or folder, an image-stack folder with "
                              "manifest.json/manifest.csv, or a manifest file")
