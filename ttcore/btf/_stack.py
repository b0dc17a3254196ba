"""Machinery shared by the image-stack readers (UBO2003 and manifest stacks).

* :class:`Source`: a folder or a zip archive seen as a list of relative POSIX
  names. Only regular files are ever opened: entries that could escape the
  source (absolute names, ``..``, drive letters, links pointing outside a
  folder), links that cannot be resolved (dangling, loops) and anything that is
  not a regular file (FIFOs, devices, sockets) are refused; zip members are
  checked against a declared-size and compression-ratio budget *before* they
  are decompressed (a decompression bomb is refused from the archive's table of
  contents), then streamed into a private scratch folder that is always removed.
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
import stat
import tempfile
import threading
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import OpenImageIO as oiio

from .._atomic import AtomicOutput, scratch_folder
from ..progress import ProgressCallback, report, scaled
from .cache import ArrayBuilder, fingerprint, lookup, make_key
from .dataset import BTF
from .directions import Directions
from .errors import BTFFormatError

log = logging.getLogger(__name__)

#: Largest zip member accepted (bytes, decompressed, as declared): far above any texture image.
MAX_MEMBER_BYTES = 512 << 20
#: Largest declared expansion (decompressed / compressed bytes) of a zip member above
#: :data:`RATIO_FREE_BYTES`; images (JPEG, PNG, EXR) are compressed already and stay near 1.
MAX_RATIO = 100
#: Members up to this size may have any ratio (a tiny flat image deflates very well).
RATIO_FREE_BYTES = 1 << 20
_CHUNK = 1 << 20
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


def file_problem(path: Path, root: Path | None = None) -> str | None:
    """Why ``path`` must not be opened (``None``: a regular file, inside ``root`` if given).

    Never opens anything: a FIFO is recognised without blocking. Links are
    resolved with the operating system's bounded resolution (a loop is an error).
    """
    try:
        st = os.lstat(path)
        if stat.S_ISLNK(st.st_mode):
            target = path.resolve(strict=True)
            if root is not None and not target.is_relative_to(root):
                return "a link leading outside the folder"
            st = os.stat(target)
    except (OSError, RuntimeError):  # dangling, a loop (RuntimeError before Python 3.13)
        return "a link that cannot be resolved (dangling or a loop)"
    if stat.S_ISREG(st.st_mode):
        return None
    kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
            else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "a folder" if stat.S_ISDIR(st.st_mode) else "special")
    return f"{kind}, not a regular file"


def member_problem(info: zipfile.ZipInfo, archive_bytes: int) -> str | None:
    """Why zip member ``info`` must not be decompressed (``None``: within the budget)."""
    size, packed = info.file_size, info.compress_size
    if size > MAX_MEMBER_BYTES:
        return (f"declares {size} bytes, more than any image accepted "
                f"({MAX_MEMBER_BYTES} bytes)")
    if packed > archive_bytes:
        return f"declares {packed} compressed bytes, more than the whole archive holds"
    if size > RATIO_FREE_BYTES and size > MAX_RATIO * max(packed, 1):
        return (f"would expand {size / max(packed, 1):.0f}-fold ({packed} to {size} bytes), "
                f"more than the {MAX_RATIO}-fold an image can (a decompression bomb?)")
    return None


class Source:
    """A folder or zip archive of regular files addressed by relative POSIX names.

    Attributes
    ----------
    names
        The usable entries, sorted.
    refused
        Entries that are unsafe to read (see the module docs); :attr:`reasons`
        says why for each.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.names: list[str] = []
        self.refused: list[str] = []
        self.reasons: dict[str, str] = {}
        self._zip: zipfile.ZipFile | None = None
        self._members: dict[str, zipfile.ZipInfo] = {}
        self._scratch: contextlib.ExitStack | None = None
        self._tmp: Path | None = None
        self._counter = itertools.count()
        if self.path.is_dir():
            self._list_folder()
        else:
            self._open_zip()

    @property
    def is_zip(self) -> bool:
        return self._zip is not None

    def _refuse(self, name: str, why: str) -> None:
        self.refused.append(name)
        self.reasons[name] = why

    def _list_folder(self) -> None:
        root = self.path.resolve()
        self._root = root
        for dirpath, _dirs, files in os.walk(root):  # links to folders are not entered
            for f in files:
                full = Path(dirpath) / f
                rel = full.relative_to(root).as_posix()
                why = file_problem(full, root)
                if why is None:
                    self.names.append(rel)
                else:
                    self._refuse(rel, why)
        self.names.sort()

    def _open_zip(self) -> None:
        why = file_problem(self.path)
        if why is not None:
            raise BTFFormatError(self.path, f"not a readable zip archive ({why})")
        try:
            zf = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise BTFFormatError(self.path, f"not a readable zip archive ({exc})",
                                 hint="the download may be truncated or corrupt: "
                                      "fetch it again") from None
        self._zip = zf
        self._bytes = os.fstat(zf.fp.fileno()).st_size if zf.fp is not None else 0
        for info in zf.infolist():
            name = info.filename
            if hostile(name):
                self._refuse(name, "a name that escapes the archive")
                continue
            if info.is_dir():
                continue
            self._members[name] = info
            self.names.append(name)
        self.names.sort()

    def check_not_hostile(self) -> None:
        """Raise if any entry is unsafe to read (escapes the source, not a regular file)."""
        if self.refused:
            raise BTFFormatError(
                self.path, "entries that are unsafe to read (they escape the source, or are "
                           "not regular files) were refused",
                refused=[f"{n} ({self.reasons[n]})" for n in self.refused],
                hint="absolute names, '..', links leading outside or nowhere and "
                     "non-regular files are never read; nothing was read")

    def check_members(self, names: Iterable[str]) -> None:
        """Raise if a zip member among ``names`` is beyond the decompression budget.

        Reads only the archive's table of contents, so a bomb is refused at once.
        """
        if self._zip is None:
            return
        bad = []
        for name in names:
            why = member_problem(self._members[name], self._bytes)
            if why is not None:
                bad.append(f"{name} {why}")
        if bad:
            raise BTFFormatError(self.path, "archive members beyond the decompression budget "
                                            "were refused", refused=bad,
                                 hint="the archive is damaged or hostile; nothing was "
                                      "decompressed")

    @contextlib.contextmanager
    def local(self, name: str) -> Iterator[str]:
        """A file system path holding the entry ``name`` (temporary for zip members)."""
        if self._zip is None:
            path = self._root / name
            why = file_problem(path, self._root)  # it may have changed since the listing
            if why is not None:
                raise _ImageError(name, f"is {why}")
            yield str(path)
            return
        if self._tmp is None:
            raise RuntimeError("Source.local() on a zip needs the source opened with 'with'")
        info = self._members[name]
        why = member_problem(info, self._bytes)
        if why is not None:
            raise _ImageError(name, why)
        suffix = PurePosixPath(name).suffix.lower()[:16]
        tmp = os.path.join(self._tmp, f"{next(self._counter)}{suffix}")
        try:
            try:
                with self._zip.open(info) as src, open(tmp, "wb") as dst:
                    left = info.file_size + 1    # never more than declared
                    while left > 0:
                        chunk = src.read(min(_CHUNK, left))
                        if not chunk:
                            break
                        dst.write(chunk)
                        left -= len(chunk)
                    if left <= 0:
                        raise _ImageError(name, "expands beyond its declared size")
            except (zipfile.BadZipFile, zlib.error, EOFError, ValueError,
                    NotImplementedError, RuntimeError) as exc:
                raise _ImageError(name, f"cannot be extracted ({exc})") from None
            yield tmp
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    def __enter__(self) -> Source:
        if self._zip is not None:
            self._scratch = contextlib.ExitStack()
            self._tmp = self._scratch.enter_context(
                scratch_folder(tempfile.gettempdir(), "ttbtf-zip"))
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._scratch is not None:
            self._scratch.close()
            self._scratch = self._tmp = None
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


def read_grid(source: Source, grid: dict[tuple[int, int], str], key: str | None,
              dec: Decoding, dtype: type[np.generic], *, views: Directions,
              lights: Directions, encoding: str, name: str, reader: str, kind: str,
              label: str, provenance: dict[str, Any], progress: ProgressCallback | None
              ) -> BTF:
    """A reader's last step: every image of ``grid`` decoded (:func:`decode_grid`) into a
    new ``(X, Y, C, V, L)`` array of ``dtype`` (cached under ``key``, see
    :class:`~ttcore.btf.cache.ArrayBuilder`) and wrapped as a BTF.

    ``kind`` and ``label`` name the source in messages (``"UBO2003 material"``,
    ``"wool.zip"``); the provenance is ``reader``, :func:`describe_source`, the reader's
    own ``provenance`` entries, then the crop's.
    """
    r = dec.region
    shape = (r.nx, r.ny, dec.channels, len(views), len(lights))
    with ArrayBuilder(key, shape, dtype, f"{kind} {label}") as b:
        decode_grid(source, grid, b.array, dec, scaled(progress, 0.0, 0.99),
                    what=f"decoding {label}:")
        prov = {"reader": reader, **describe_source(source), **provenance, **r.describe()}
        return finish(b, views, lights, encoding, name, prov)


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
    renamed into place (both by :class:`ttcore._atomic.AtomicOutput`). ``extra``
    adds small files (e.g. a manifest). uint8 data is written as is, float data
    of ``"srgb8"`` BTFs rounded and clipped to 0..255 when the extension is 8-bit
    (JPEG, PNG), float32 otherwise.
    Cancellation or an error leaves nothing behind.

    Raises
    ------
    ttcore._atomic.OutputError
        If ``target`` cannot be written (an existing non-empty folder, a
        non-regular file, an unwritable folder).
    """
    as_zip = zip_top is not None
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
    out = AtomicOutput(target, kind="file" if as_zip else "folder")
    try:
        with contextlib.ExitStack() as stack:  # unwinds: pool, zip, scratch folder
            root = str(stack.enter_context(scratch_folder(target.parent, target.name))
                       if as_zip else out.tmp)
            zf = (stack.enter_context(zipfile.ZipFile(out.tmp, "w", zipfile.ZIP_STORED))
                  if as_zip else None)
            pool = ThreadPoolExecutor(max_workers=workers(), thread_name_prefix="ttbtf-encode")
            stack.callback(pool.shutdown, wait=True, cancel_futures=True)
            written = pool.map(encode, groups)
            done = 0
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
        # the last cancellation point comes before the rename: once renamed, the output stays
        report(progress, 1.0, f"wrote {target.name}")
        out.commit()
    finally:
        out.discard()
    log.info("wrote %s (%d images)", target, n)
    return target
