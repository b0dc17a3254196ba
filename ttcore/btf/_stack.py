"""Machinery shared by the image-stack readers (UBO2003 and manifest stacks).

* :class:`Source`: a folder or a zip archive seen as a list of relative POSIX
  names; names that escape the source (absolute, ``..``, drive letters, links
  pointing outside a folder) are refused; zip members are handed to
  OpenImageIO through a private temporary folder that is always removed.
* :class:`Region`: the crop and stride applied while decoding, so a crop never
  allocates more than its result.
* :func:`decode_grid`: decodes one image per (view, light) cell in parallel
  threads (OpenImageIO releases the GIL) straight into the preallocated
  ``(X, Y, C, V, L)`` result, with progress and cancellation.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import re
import shutil
import tempfile
import threading
import zipfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import OpenImageIO as oiio

from ..progress import ProgressCallback, report
from .cache import ArrayBuilder, fingerprint, lookup, make_key
from .dataset import BTF
from .directions import Directions
from .errors import BTFFormatError

log = logging.getLogger(__name__)

#: Largest zip member accepted (bytes, decompressed): far above any texture image.
MAX_MEMBER_BYTES = 512 << 20
_DRIVE = re.compile(r"^[A-Za-z]:")

Crop = Any
"""``None``; ``(x, y, width, height)`` in pixels; ``(x_slice, y_slice)``; or one int ``n``
for the centred ``n x n`` window."""


def workers() -> int:
    """Number of decoding threads (the machine's cores, at most 8)."""
    return max(1, min(8, os.cpu_count() or 2))


def is_hidden(name: str) -> bool:
    """Junk that archivers add (``__MACOSX``, dot files such as ``._x.jpg``, ``.DS_Store``)."""
    return any(part.startswith(".") or part == "__MACOSX" for part in name.split("/"))


def hostile(name: str) -> bool:
    """Whether ``name`` (as stored in an archive or manifest) could escape its root."""
    if not name or "\x00" in name or name.startswith(("/", "\\")) or _DRIVE.match(name):
        return True
    return any(part == ".." for part in re.split(r"[/\\]", name))


class Source:
    """A folder or zip archive of files addressed by relative POSIX names."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.names: list[str] = []
        self.refused: list[str] = []
        self._zip: zipfile.ZipFile | None = None
        self._members: dict[str, zipfile.ZipInfo] = {}
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._counter = itertools.count()
        if self.path.is_dir():
            self._list_folder()
        else:
            self._open_zip()

    @property
    def is_zip(self) -> bool:
        return self._zip is not None

    def _list_folder(self) -> None:
        root = self.path.resolve()
        for dirpath, _dirs, files in os.walk(root):
            for f in files:
                full = Path(dirpath) / f
                rel = full.relative_to(root).as_posix()
                if full.is_symlink():
                    try:
                        target = full.resolve(strict=True)
                    except OSError:
                        self.refused.append(rel)
                        continue
                    if not target.is_relative_to(root):
                        self.refused.append(rel)
                        continue
                self.names.append(rel)
        self.names.sort()
        self._root = root

    def _open_zip(self) -> None:
        try:
            zf = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise BTFFormatError(self.path, f"not a readable zip archive ({exc})",
                                 hint="the download may be truncated or corrupt: "
                                      "fetch it again") from None
        self._zip = zf
        for info in zf.infolist():
            name = info.filename
            if info.is_dir():
                continue
            if hostile(name):
                self.refused.append(name)
                continue
            self._members[name] = info
            self.names.append(name)
        self.names.sort()

    def check_not_hostile(self) -> None:
        """Raise if any entry tries to escape the source."""
        if self.refused:
            raise BTFFormatError(
                self.path, "entries whose names escape the source were refused",
                refused=self.refused,
                hint="the source is unsafe (absolute paths, '..' or outside links); "
                     "nothing was read")

    @contextlib.contextmanager
    def local(self, name: str) -> Iterator[str]:
        """A file system path holding the entry ``name`` (temporary for zip members)."""
        if self._zip is None:
            yield str(self._root / name)
            return
        if self._tmp is None:
            raise RuntimeError("Source.local() on a zip needs the source opened with 'with'")
        info = self._members[name]
        if info.file_size > MAX_MEMBER_BYTES:
            raise _ImageError(name, f"is {info.file_size} bytes, larger than any image "
                                    f"accepted ({MAX_MEMBER_BYTES} bytes)")
        suffix = PurePosixPath(name).suffix.lower()
        tmp = os.path.join(self._tmp.name, f"{next(self._counter)}{suffix}")
        try:
            with self._zip.open(info) as src:
                data = src.read(MAX_MEMBER_BYTES + 1)
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
            raise _ImageError(name, f"cannot be extracted ({exc})") from None
        try:
            with open(tmp, "wb") as f:
                f.write(data)
            yield tmp
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    def __enter__(self) -> Source:
        if self._zip is not None:
            self._tmp = tempfile.TemporaryDirectory(prefix="ttbtf-zip-")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        if self._zip is not None:
            self._zip.close()


class _ImageError(Exception):
    """One image could not be used (wrapped into a BTFFormatError by the reader)."""

    def __init__(self, name: str, problem: str) -> None:
        super().__init__(f"{name!r} {problem}")
        self.name = name


@dataclass(frozen=True)
class Region:
    """Pixel window ``[x0, x1) x [y0, y1)``, strides ``sx, sy``, of a ``width x height`` image."""

    width: int
    height: int
    x0: int
    x1: int
    sx: int
    y0: int
    y1: int
    sy: int

    @property
    def nx(self) -> int:
        return len(range(self.x0, self.x1, self.sx))

    @property
    def ny(self) -> int:
        return len(range(self.y0, self.y1, self.sy))

    @property
    def full(self) -> bool:
        return (self.x0, self.x1, self.sx, self.y0, self.y1, self.sy) == (
            0, self.width, 1, 0, self.height, 1)

    def describe(self) -> dict[str, list[int]]:
        return {"x": [self.x0, self.x1, self.sx], "y": [self.y0, self.y1, self.sy]}


def make_region(crop: Crop, step: int | Sequence[int] | None, width: int,
                height: int) -> Region:
    """Resolve the user's ``crop`` and ``step`` against an image size.

    Parameters
    ----------
    crop
        ``None`` (whole image); ``(x, y, width, height)`` in pixels; a pair of
        slices ``(x_slice, y_slice)``; or an int ``n`` for the centred ``n x n``
        window.
    step
        Spatial stride: ``None``, an int or ``(sx, sy)``.
    """
    if step is None:
        sx = sy = 1
    elif isinstance(step, (int, np.integer)):
        sx = sy = int(step)
    else:
        sx, sy = (int(s) for s in step)
    if sx < 1 or sy < 1:
        raise ValueError(f"step must be >= 1, got {step!r}")
    if crop is None:
        xs, ys = slice(None), slice(None)
    elif isinstance(crop, (int, np.integer)):
        n = int(crop)
        if not 1 <= n <= min(width, height):
            raise ValueError(f"crop {n} does not fit a {width} x {height} image")
        x0, y0 = (width - n) // 2, (height - n) // 2
        xs, ys = slice(x0, x0 + n), slice(y0, y0 + n)
    elif len(crop) == 2 and all(isinstance(c, slice) for c in crop):
        xs, ys = crop
    elif len(crop) == 4:
        x0, y0, w, h = (int(c) for c in crop)
        if x0 < 0 or y0 < 0 or w < 1 or h < 1 or x0 + w > width or y0 + h > height:
            raise ValueError(f"crop (x={x0}, y={y0}, width={w}, height={h}) does not fit a "
                             f"{width} x {height} image")
        xs, ys = slice(x0, x0 + w), slice(y0, y0 + h)
    else:
        raise ValueError(f"crop must be None, an int, (x, y, width, height) or two slices, "
                         f"got {crop!r}")
    bx, by = xs.indices(width), ys.indices(height)
    if bx[2] < 1 or by[2] < 1:
        raise ValueError(f"crop slices must have positive steps, got {crop!r}")
    r = Region(width, height, bx[0], max(bx[0], bx[1]), bx[2] * sx,
               by[0], max(by[0], by[1]), by[2] * sy)
    if r.nx == 0 or r.ny == 0:
        raise ValueError(f"crop {crop!r} selects no pixels of a {width} x {height} image")
    return r


@dataclass(frozen=True)
class ImageInfo:
    """What the first image of a stack says about all of them."""

    width: int
    height: int
    channels: int
    basetype: str  # OIIO's type name: "uint8", "uint16", "half", "float", ...

    @property
    def is_float(self) -> bool:
        return self.basetype in ("half", "float", "double")


def probe(source: Source, name: str) -> ImageInfo:
    """Read only the header of image ``name``."""
    try:
        with source.local(name) as path:
            inp = oiio.ImageInput.open(path)
            if inp is None:
                raise _ImageError(name, f"is not a readable image ({_oiio_error(path)})")
            try:
                s = inp.spec()
                return ImageInfo(s.width, s.height, s.nchannels, str(s.format))
            finally:
                inp.close()
    except _ImageError as exc:
        raise BTFFormatError(source.path, "an image cannot be used", corrupt=[str(exc)],
                             hint="replace or re-download the file") from None


def _oiio_error(path: str) -> str:
    msg = oiio.geterror().strip()
    return msg.replace(path, "<image>") if msg else "unknown OpenImageIO error"


@dataclass(frozen=True)
class Decoding:
    """How to turn each image into a ``(nx, ny, C)`` block of the result."""

    region: Region
    info: ImageInfo
    channels: int  # channels read (the first ``channels`` of each image)
    typedesc: str  # "uint8" or "float"
    scale: float = 1.0  # multiply after reading (e.g. 255 for 16-bit sources as 0..255)


def _decode_one(path: str, name: str, out: np.ndarray, dec: Decoding) -> None:
    """Decode image ``name`` at ``path`` into ``out``, ``(ny, nx, C)`` rows x columns."""
    r, info = dec.region, dec.info
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise _ImageError(name, f"is not a readable image ({_oiio_error(path)})")
    try:
        s = inp.spec()
        if ((s.width, s.height, s.nchannels) != (info.width, info.height, info.channels)
                or (str(s.format) in ("half", "float", "double")) != info.is_float):
            raise _ImageError(name, f"is {s.width} x {s.height} with {s.nchannels} channels "
                                    f"of {s.format}; the stack's first image is {info.width} x "
                                    f"{info.height} with {info.channels} of {info.basetype}")
        px = inp.read_scanlines(0, 0, s.y + r.y0, s.y + r.y1, s.z, 0, dec.channels,
                                dec.typedesc)
        err = inp.geterror()
        if px is None or err:
            raise _ImageError(name, f"is corrupt ({err.replace(path, '<image>') or 'no data'})")
    finally:
        inp.close()
    px = np.asarray(px).reshape(r.y1 - r.y0, s.width, dec.channels)
    block = px[:: r.sy, r.x0: r.x1: r.sx]
    if dec.scale != 1.0:
        np.multiply(block, dec.scale, out=out, casting="same_kind")
    else:
        out[...] = block


#: Bytes of the per-thread staging buffer (images of one view, decoded before the transpose).
STAGING_BYTES = 32 << 20


def decode_grid(source: Source, grid: dict[tuple[int, int], str], out: np.ndarray,
                dec: Decoding, progress: ProgressCallback | None,
                what: str = "decoding") -> None:
    """Decode ``grid[(v, l)]`` into ``out[:, :, :, v, l]`` for every cell, in parallel.

    Writing one image into the ``(X, Y, C, V, L)`` array touches a byte on
    every page of it (``v`` and ``l`` are the fastest axes), which costs ~7x the
    decoding itself. So each thread decodes a run of lights of one view into a
    small contiguous staging buffer (at most :data:`STAGING_BYTES`, twice per
    thread) and copies the run over with runs contiguous along ``l``.

    Raises
    ------
    BTFFormatError
        When an image is unreadable, corrupt or differs in size/channels from the first.
    Cancelled
        When ``progress`` asked to stop (remaining work is abandoned).
    """
    nx, ny, nc, n_views, n_lights = out.shape
    if len(grid) != n_views * n_lights:
        raise ValueError(f"decode_grid needs a complete grid, got {len(grid)} cells")
    n = len(grid)
    batch = max(1, min(n_lights, STAGING_BYTES // (nx * ny * nc * out.itemsize)))
    tasks = [(v, l0, min(n_lights, l0 + batch)) for v in range(n_views)
             for l0 in range(0, n_lights, batch)]
    stop = threading.Event()
    local = threading.local()

    def work(task: tuple[int, int, int]) -> int:
        v, l0, l1 = task
        if not hasattr(local, "buf"):
            local.buf = np.empty((batch, ny, nx, nc), out.dtype)
            local.pixels_by_light = np.empty((ny * nx * nc, batch), out.dtype)
        buf, tbuf, m = local.buf, local.pixels_by_light, l1 - l0
        for k, l in enumerate(range(l0, l1)):  # noqa: E741
            if stop.is_set():
                return 0
            name = grid[(v, l)]
            with source.local(name) as path:
                _decode_one(path, name, buf[k], dec)
        # two steps beat one 4-D transposing copy by ~2x: a 2-D transpose, then
        # runs of m contiguous values into the result
        np.copyto(tbuf[:, :m], buf[:m].reshape(m, -1).T)
        out[:, :, :, v, l0:l1] = tbuf[:, :m].reshape(ny, nx, nc, m).transpose(1, 0, 2, 3)
        return m

    done = 0
    report(progress, 0.0, f"{what} {n} images")
    pool = ThreadPoolExecutor(max_workers=workers(), thread_name_prefix="ttbtf-decode")
    try:
        pending: set[Future[int]] = {pool.submit(work, t) for t in tasks}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                done += fut.result()
            report(progress, done / n, f"{what} {done}/{n} images")
    except _ImageError as exc:
        raise BTFFormatError(source.path, "an image cannot be used", corrupt=[str(exc)],
                             hint="replace or re-download the file") from None
    finally:
        stop.set()
        pool.shutdown(wait=True, cancel_futures=True)


def describe_source(source: Source) -> dict[str, Any]:
    """Provenance entry for a source."""
    return {"source": str(source.path.resolve()), "container": "zip" if source.is_zip
            else "folder"}


def _jsonable_crop(crop: Crop) -> Any:
    if crop is None or isinstance(crop, (int, np.integer)):
        return None if crop is None else int(crop)
    return [[c.start, c.stop, c.step] if isinstance(c, slice) else int(c) for c in crop]


def _jsonable_step(step: int | Sequence[int] | None) -> Any:
    if step is None or isinstance(step, (int, np.integer)):
        return None if step is None else int(step)
    return [int(s) for s in step]


def btf_from_cache(arr: np.ndarray, meta: dict[str, Any]) -> BTF:
    """Rebuild a BTF from a cache entry's array and metadata."""
    return BTF(arr, Directions.from_dict(meta["views"]), Directions.from_dict(meta["lights"]),
               encoding=meta["encoding"], name=meta["name"], provenance=meta["provenance"])


def finish(builder: ArrayBuilder, views: Directions, lights: Directions, encoding: str,
           name: str, provenance: dict[str, Any]) -> BTF:
    """Commit a filled :class:`ArrayBuilder` and wrap the result as a BTF."""
    meta = {"name": name, "encoding": encoding, "views": views.to_dict(),
            "lights": lights.to_dict(), "provenance": provenance}
    return btf_from_cache(builder.commit(meta), meta)


def open_cached(reader: str, path: str | os.PathLike[str], crop: Crop,
                step: int | Sequence[int] | None, progress: ProgressCallback | None,
                cache: bool, build: Callable[[str | None], BTF]) -> BTF:
    """Serve ``reader``'s result for ``path`` from the cache, or ``build(key)`` it.

    A cropped request is also served from a cached full conversion (as a view of
    the memory map). ``build`` receives the key to store under (``None``: do not cache).
    """
    if not cache:
        return build(None)
    fp = fingerprint(path)
    key = make_key(reader, fp, {"crop": _jsonable_crop(crop), "step": _jsonable_step(step)})
    hit = lookup(key)
    if hit is not None:
        report(progress, 1.0, "loaded from cache")
        return btf_from_cache(*hit)
    if crop is not None or step is not None:
        full = lookup(make_key(reader, fp, {"crop": None, "step": None}))
        if full is not None:
            btf = btf_from_cache(*full)
            r = make_region(crop, step, btf.shape[0], btf.shape[1])
            report(progress, 1.0, "cropped from the cached full conversion")
            return btf.crop(x=slice(r.x0, r.x1, r.sx), y=slice(r.y0, r.y1, r.sy))
    return build(key)


def write_image(path: str, img: np.ndarray, quality: int = 95) -> None:
    """Write an ``(rows, cols, channels)`` uint8 or float32 array with OpenImageIO.

    The file format follows the extension; JPEGs get ``quality``.
    """
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise OSError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
    fmt = "float" if img.dtype == np.float32 else str(img.dtype)
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], img.shape[2], fmt)
    if path.lower().endswith((".jpg", ".jpeg")):
        spec.attribute("Compression", f"jpeg:{int(quality)}")
    try:
        if not (out.open(path, spec) and out.write_image(img)):
            raise OSError(f"OpenImageIO failed writing {path}: {out.geterror()}")
    finally:
        out.close()


def write_images(btf: BTF, items: Sequence[tuple[str, int, int]], target: Path, *,
                 zip_top: str | None = None, quality: int = 95,
                 extra: dict[str, bytes] | None = None,
                 progress: ProgressCallback | None = None) -> Path:
    """Write ``btf``'s image ``(v, l)`` as relative ``name`` for each ``(name, v, l)``.

    Encodes in parallel threads. With ``zip_top`` the images go into the zip
    archive ``target`` under the folder ``zip_top`` (stored uncompressed: JPEG
    and PNG are compressed already), replacing it atomically; otherwise into the
    folder ``target`` (which must not exist or be empty), built beside it and
    renamed into place. ``extra`` adds small files (e.g. a manifest). uint8 data
    is written as is, float data of ``"srgb8"`` BTFs rounded and clipped to
    0..255 when the extension is 8-bit (JPEG, PNG), float32 otherwise.
    Cancellation or an error leaves nothing behind.
    """
    as_zip = zip_top is not None
    if not as_zip and target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise FileExistsError(f"{target} exists and is not an empty folder; choose a new one")
    target.parent.mkdir(parents=True, exist_ok=True)
    n = len(items)

    # Reading one image out of the (X, Y, C, V, L) array touches a byte on every
    # page of it; so each task gathers a run of lights of one view at once (runs
    # contiguous along l), transposes that block in two steps and then encodes.
    img_bytes = btf.shape[0] * btf.shape[1] * btf.shape[2] * btf.data.itemsize
    batch = max(1, STAGING_BYTES // img_bytes)
    groups: list[list[int]] = []
    for k, (_, v, l) in enumerate(items):  # noqa: E741
        g = groups[-1] if groups else None
        if g and items[g[-1]][1] == v and items[g[-1]][2] == l - 1 and len(g) < batch:
            g.append(k)
        else:
            groups.append([k])

    def encode(group: list[int]) -> list[str]:
        v, l0 = items[group[0]][1], items[group[0]][2]
        m = len(group)
        X, Y, C = btf.shape[:3]
        block = np.reshape(btf.data[:, :, :, v, l0:l0 + m], (X * Y * C, m))
        by_light = np.ascontiguousarray(np.ascontiguousarray(block).T).reshape(m, X, Y, C)
        paths = []
        for j, k in enumerate(group):
            name = items[k][0]
            img = by_light[j].transpose(1, 0, 2)
            eight_bit = name.lower().endswith((".jpg", ".jpeg", ".png"))
            if eight_bit and img.dtype != np.uint8:
                img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
            elif not eight_bit:
                img = img.astype(np.float32, copy=False)
            out_path = os.path.join(root, *name.split("/"))
            os.makedirs(os.path.dirname(out_path), exist_ok=True)
            write_image(out_path, np.ascontiguousarray(img), quality)
            paths.append(out_path)
        return paths

    report(progress, 0.0, f"writing {target.name}")
    work = tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent)
    root = os.path.join(work, "images")
    os.makedirs(root)
    tmp_zip = os.path.join(work, "archive.zip")
    pool = ThreadPoolExecutor(max_workers=workers(), thread_name_prefix="ttbtf-encode")
    try:
        written = pool.map(encode, groups)
        zf = zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_STORED) if as_zip else None
        done = 0
        try:
            for group, files in zip(groups, written, strict=True):
                for k, file in zip(group, files, strict=True):
                    if zf is not None:
                        zf.write(file, f"{zip_top}/{items[k][0]}")
                        os.unlink(file)
                done += len(group)
                report(progress, done / n, f"writing {target.name}")
            for name, blob in (extra or {}).items():
                if zf is not None:
                    zf.writestr(f"{zip_top}/{name}", blob)
                else:
                    Path(root, name).write_bytes(blob)
        finally:
            if zf is not None:
                zf.close()
        if as_zip:
            os.replace(tmp_zip, target)
        else:
            if target.exists():
                target.rmdir()
            os.replace(root, target)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(work, ignore_errors=True)
    report(progress, 1.0, f"wrote {target.name}")
    log.info("wrote %s (%d images)", target, n)
    return target
