"""Chunked on-disk BTF stores (zarr v3): dense BTFs larger than memory.

A store is one zarr v3 array of shape ``(X, Y, C, V, L)`` in a ``.zarr`` folder,
chunked along the texel axes only: a chunk is a tile of ``tile x tile`` texels
with all colours, views and lights, so every pass of the streamed
decompositions (:mod:`ttcore.scale`) reads whole chunks, and any zarr reader
(zarr-python, tensorstore, zarr.js, ...) can open it. The dataset's metadata
lives in the array's attributes under ``"ttbtf"``::

    {"format": "ttbtf-btf-store", "version": 1, "axes": ["x", "y", "c", "v", "l"],
     "name": ..., "encoding": "srgb8" | "linear", "views": {"theta": [...], "phi": [...]},
     "lights": {...}, "provenance": {...}}

Stores are written tile by tile from any source (:func:`save_zarr` for a BTF,
whose data may be a memory-mapped cache entry or a lazily decoded array;
:func:`write_store` for a generator), into a temporary folder renamed into
place at the end (:func:`ttcore._atomic.atomic_dir`): an interrupted write
leaves nothing. Needs the ``scale`` extra (zarr).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_dir
from .._extras import require
from .._validate import check_memory
from ..progress import ProgressCallback, report
from ._stack import Crop, make_region
from .dataset import AXES, BTF
from .directions import Directions
from .errors import BTFFormatError

__all__ = ["DEFAULT_TILE", "FORMAT", "SUFFIX", "BTFStore", "Layout", "Tile", "cached_store",
           "is_store", "open_store", "read_zarr", "save_zarr", "write_store"]

log = logging.getLogger(__name__)

#: Value of ``attrs["ttbtf"]["format"]``.
FORMAT = "ttbtf-btf-store"
_VERSION = 1
#: Folder suffix of a store.
SUFFIX = ".zarr"
#: Texels a side of one chunk (a 16 x 16 tile of a 151 x 151-direction BTF: 17.5 MB uint8).
DEFAULT_TILE = 16
_DTYPES = ("uint8", "float16", "float32")


class _Chunked:
    """What a store and its :class:`Layout` share: the sizes that follow from the shape,
    the dtype and the chunks (``tile_shape`` texels in x and y, whole along c, v, l)."""

    shape: tuple[int, int, int, int, int]
    dtype: np.dtype
    tile_shape: tuple[int, int]

    @property
    def nbytes(self) -> int:
        """Bytes of the uncompressed array (what a pass reads, decoded)."""
        return math.prod(self.shape) * self.dtype.itemsize

    @property
    def tile_bytes(self) -> int:
        """Bytes of the largest decoded chunk."""
        return math.prod(self.tile_shape) * math.prod(self.shape[2:]) * self.dtype.itemsize

    def tiles(self) -> list[Tile]:
        """Every chunk, x-major (the rows of a TT unfolding in tile order)."""
        X, Y = self.shape[:2]
        tx, ty = self.tile_shape
        return [Tile(x, min(X, x + tx), y, min(Y, y + ty))
                for x in range(0, X, tx) for y in range(0, Y, ty)]


@dataclass(frozen=True)
class Layout(_Chunked):
    """The geometry of a store (what a plan needs), for a store or one not yet written."""

    label: str
    shape: tuple[int, int, int, int, int]
    dtype: np.dtype
    tile_shape: tuple[int, int]

    @classmethod
    def of(cls, btf: BTF, tile: int = DEFAULT_TILE) -> Layout:
        """The layout ``btf`` would have as a store with ``tile x tile`` chunks."""
        shape = btf.shape
        return cls(btf.name, shape, np.dtype(str(btf.data.dtype)),
                   (min(tile, shape[0]), min(tile, shape[1])))


@dataclass(frozen=True)
class Tile:
    """One chunk of a store: texels ``x0:x1`` by ``y0:y1`` (all colours and directions)."""

    x0: int
    x1: int
    y0: int
    y1: int

    @property
    def key(self) -> tuple[slice, slice]:
        return slice(self.x0, self.x1), slice(self.y0, self.y1)

    @property
    def texels(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


def _zarr() -> Any:
    return require("zarr", "a .zarr BTF store")


def is_store(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a folder that looks like a zarr store (``.zarr`` or ``zarr.json``)."""
    p = Path(path)
    return p.is_dir() and (p.suffix.lower() == SUFFIX or (p / "zarr.json").is_file())


class BTFStore(_Chunked):
    """A BTF in a chunked zarr store, read tile by tile.

    Parameters
    ----------
    path
        The ``.zarr`` folder.

    Raises
    ------
    BTFFormatError
        If the folder is not a ttbtf BTF store (no zarr array, foreign or
        inconsistent metadata).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        zarr = _zarr()
        self.path = Path(path)
        try:
            arr = zarr.open_array(str(self.path), mode="r")
        except Exception as exc:  # zarr raises several kinds for a folder that is no array
            raise BTFFormatError(self.path, f"not a zarr array ({type(exc).__name__}: {exc})",
                                 hint="write stores with 'ttbtf convert INPUT -o OUT.zarr'"
                                 ) from None
        meta = dict(arr.attrs).get("ttbtf")
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise BTFFormatError(self.path, "a zarr array without ttbtf BTF metadata "
                                 "(attrs['ttbtf'])", hint="write stores with 'ttbtf convert'")
        if meta.get("version") != _VERSION:
            raise BTFFormatError(self.path, f"store version {meta.get('version')!r} is not "
                                 f"{_VERSION}", hint="convert the source again")
        if arr.ndim != 5 or str(arr.dtype) not in _DTYPES:
            raise BTFFormatError(self.path, f"array {arr.shape} {arr.dtype} is not a 5-D "
                                 f"{'/'.join(_DTYPES)} BTF")
        chunks = tuple(int(c) for c in arr.chunks)
        if chunks[2:] != tuple(arr.shape[2:]):
            raise BTFFormatError(self.path, f"chunks {chunks} split the colour or direction "
                                 "axes; a BTF store is chunked along x and y only")
        try:
            self.views = Directions.from_dict(meta["views"])
            self.lights = Directions.from_dict(meta["lights"])
        except (KeyError, ValueError, TypeError) as exc:
            raise BTFFormatError(self.path, f"bad direction tables: {exc}") from None
        if (len(self.views), len(self.lights)) != tuple(arr.shape[3:]):
            raise BTFFormatError(self.path, f"{len(self.views)} views and {len(self.lights)} "
                                 f"lights in the metadata, array shape {arr.shape}")
        self.array = arr
        self.shape = tuple(int(n) for n in arr.shape)  # type: ignore[assignment]
        self.dtype = np.dtype(str(arr.dtype))
        self.encoding: str = meta.get("encoding", "srgb8")
        if self.encoding not in ("srgb8", "linear"):
            raise BTFFormatError(self.path, f"unknown encoding {self.encoding!r}")
        self.name: str = str(meta.get("name", self.path.stem))
        self.provenance: dict[str, Any] = dict(meta.get("provenance") or {})
        self.tile_shape: tuple[int, int] = chunks[:2]  # type: ignore[assignment]
        self.label = self.path.name

    # ---- description
    @property
    def layout(self) -> Layout:
        return Layout(self.path.name, self.shape, self.dtype, self.tile_shape)

    @property
    def peak(self) -> float:
        """PSNR peak: 255 for 8-bit data, else the data maximum (one pass, then remembered)."""
        if self.encoding == "srgb8":
            return 255.0
        if "peak" not in self.provenance:
            self.provenance["peak"] = max(float(np.max(self.read(t))) for t in self.tiles())
        return float(self.provenance["peak"])

    def __repr__(self) -> str:
        return (f"BTFStore({str(self.path)!r}, shape={self.shape}, dtype={self.dtype}, "
                f"tiles={self.tile_shape})")

    def read(self, tile: Tile) -> np.ndarray:
        """One chunk as ``(x1 - x0, y1 - y0, C, V, L)`` in the store's dtype."""
        return np.asarray(self.array[tile.key])

    def metadata(self) -> dict[str, Any]:
        """The BTF's metadata (as :meth:`ttcore.btf.BTF.metadata`)."""
        return {"name": self.name, "shape": list(self.shape), "axes": list(AXES),
                "dtype": str(self.dtype), "encoding": self.encoding,
                "views": self.views.to_dict(), "lights": self.lights.to_dict(),
                "provenance": self.provenance, "store": str(self.path),
                "tile": list(self.tile_shape)}

    def to_btf(self, crop: Crop = None, step: int | Sequence[int] | None = None,
               progress: ProgressCallback | None = None) -> BTF:
        """The (cropped) BTF in memory, read tile by tile.

        Raises
        ------
        InsufficientMemoryError
            If the selected texels do not fit in memory (use :mod:`ttcore.scale`).
        """
        X, Y = self.shape[:2]
        r = make_region(crop, step, X, Y)
        xs = range(r.x0, r.x1, r.sx)
        ys = range(r.y0, r.y1, r.sy)
        shape = (len(xs), len(ys), *self.shape[2:])
        check_memory(math.prod(shape) * self.dtype.itemsize,
                     f"reading {self.path.name} into memory")
        out = np.empty(shape, dtype=self.dtype)
        tiles = [t for t in self.tiles() if t.x0 < r.x1 and t.x1 > r.x0
                 and t.y0 < r.y1 and t.y1 > r.y0]
        for i, t in enumerate(tiles):
            block = self.read(t)
            xi = [k for k, x in enumerate(xs) if t.x0 <= x < t.x1]
            yi = [k for k, y in enumerate(ys) if t.y0 <= y < t.y1]
            if xi and yi:
                sub = block[[xs[k] - t.x0 for k in xi]][:, [ys[k] - t.y0 for k in yi]]
                out[xi[0]:xi[-1] + 1, yi[0]:yi[-1] + 1] = sub
            report(progress, (i + 1) / len(tiles), f"reading {self.path.name}")
        prov = dict(self.provenance)
        prov.setdefault("store", str(self.path))
        if "reader" in prov:  # what wrote the store's source (a store keeps its provenance)
            prov["source_reader"] = prov["reader"]
        prov.update(reader="zarr store", image_size=[X, Y])  # the whole store, even cropped
        if (r.x0, r.x1, r.sx, r.y0, r.y1, r.sy) != (0, X, 1, 0, Y, 1):
            prov["crops"] = [*prov.get("crops", []), {"x": [r.x0, r.x1, r.sx],
                                                     "y": [r.y0, r.y1, r.sy]}]
        return BTF(out, self.views, self.lights, self.encoding,  # type: ignore[arg-type]
                   self.name, prov)


def open_store(path: str | os.PathLike[str]) -> BTFStore:
    """Open a BTF store (see :class:`BTFStore`)."""
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"no BTF store at {p}")
    return BTFStore(p)


def read_zarr(path: str | os.PathLike[str], crop: Crop = None,
              step: int | Sequence[int] | None = None,
              progress: ProgressCallback | None = None) -> BTF:
    """A store's (cropped) BTF in memory; the loader :func:`ttcore.btf.load` uses for ``.zarr``."""
    return open_store(path).to_btf(crop, step, progress)


def _tiles_of(shape: Sequence[int], tile: int) -> list[Tile]:
    X, Y = shape[:2]
    return [Tile(x, min(X, x + tile), y, min(Y, y + tile))
            for x in range(0, X, tile) for y in range(0, Y, tile)]


def write_store(path: str | os.PathLike[str], shape: Sequence[int], dtype: Any,
                fill: Callable[[Tile], np.ndarray], *, views: Directions, lights: Directions,
                encoding: str = "srgb8", name: str = "btf",
                provenance: dict[str, Any] | None = None, tile: int = DEFAULT_TILE,
                progress: ProgressCallback | None = None) -> BTFStore:
    """Write a store chunk by chunk: ``fill(tile)`` returns each tile's values.

    Only one tile is in memory at a time. The store appears at ``path`` only when
    complete (an existing store there is replaced); a failure or a cancellation
    from ``progress`` leaves nothing.

    Parameters
    ----------
    path
        The ``.zarr`` folder to write.
    shape, dtype
        Of the whole BTF ``(X, Y, C, V, L)``: uint8, float16 or float32.
    fill
        ``fill(tile) -> array`` of shape ``(x1 - x0, y1 - y0, C, V, L)``.
    views, lights, encoding, name, provenance
        The dataset's metadata, stored in the array's attributes.
    tile
        Texels a side of a chunk.
    progress
        ``progress(fraction, message)``; may cancel.

    Returns
    -------
    BTFStore
        The written store, opened for reading.
    """
    zarr = _zarr()
    shape = tuple(int(s) for s in shape)
    dt = np.dtype(dtype)
    if len(shape) != 5 or min(shape) < 1:
        raise ValueError(f"a BTF store needs a non-empty 5-D shape (x, y, c, v, l), got {shape}")
    if str(dt) not in _DTYPES:
        raise ValueError(f"a BTF store holds {', '.join(_DTYPES)}, got {dt}")
    if (len(views), len(lights)) != shape[3:]:
        raise ValueError(f"shape {shape} does not match {len(views)} views and "
                         f"{len(lights)} lights")
    if tile < 1:
        raise ValueError(f"tile must be >= 1, got {tile}")
    target = Path(path).expanduser()
    if target.suffix.lower() != SUFFIX:
        raise ValueError(f"a BTF store's folder name ends in {SUFFIX}, got {target.name!r}")
    meta = {"format": FORMAT, "version": _VERSION, "axes": list(AXES), "name": name,
            "encoding": encoding, "views": views.to_dict(), "lights": lights.to_dict(),
            "provenance": _jsonable(provenance or {})}
    tiles = _tiles_of(shape, tile)
    with atomic_dir(target) as tmp:
        arr = zarr.create_array(store=str(tmp), shape=shape, dtype=dt,
                                chunks=(min(tile, shape[0]), min(tile, shape[1]), *shape[2:]),
                                attributes={"ttbtf": meta},
                                dimension_names=list(AXES), zarr_format=3)
        for i, t in enumerate(tiles):
            block = np.asarray(fill(t))
            want = (t.x1 - t.x0, t.y1 - t.y0, *shape[2:])
            if block.shape != want:
                raise ValueError(f"tile {t} has shape {block.shape}, expected {want}")
            arr[t.key] = block.astype(dt, copy=False)
            report(progress, (i + 1) / len(tiles), f"writing {target.name}: tile {i + 1}"
                   f"/{len(tiles)}")
    log.info("wrote %s: %s %s in %d tiles", target, shape, dt, len(tiles))
    return BTFStore(target)


def save_zarr(btf: BTF, path: str | os.PathLike[str], progress: ProgressCallback | None = None,
              *, tile: int = DEFAULT_TILE) -> dict[str, Any]:
    """Write ``btf`` as a store, reading its data one tile at a time.

    The BTF's data may be an in-memory array, a memory-mapped cache entry or a
    lazily decoded array (only one tile is decoded at a time).

    Returns
    -------
    dict
        ``file_bytes`` (on disk), ``raw_bytes``, ``tiles``, ``tile``.
    """
    data = btf.data

    def fill(t: Tile) -> np.ndarray:
        return np.asarray(data[t.x0:t.x1, t.y0:t.y1])

    dtype = np.dtype(str(getattr(data, "dtype", "float32")))
    store = write_store(path, btf.shape, dtype, fill, views=btf.views, lights=btf.lights,
                        encoding=btf.encoding, name=btf.name, provenance=btf.provenance,
                        tile=tile, progress=progress)
    return {"file_bytes": _folder_bytes(store.path), "raw_bytes": store.nbytes,
            "tiles": len(store.tiles()), "tile": tile}


def _folder_bytes(p: Path) -> int:
    return sum(f.stat().st_size for f in _files(p))


def _files(p: Path) -> Iterator[Path]:
    for dirpath, _dirs, names in os.walk(p):
        for n in names:
            yield Path(dirpath) / n


def _jsonable(obj: Any) -> Any:
    """Provenance made JSON-safe for zarr's attributes (numpy scalars, tuples, paths)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def cached_store(btf: BTF, source: str | os.PathLike[str] | None = None,
                 params: dict[str, Any] | None = None,
                 progress: ProgressCallback | None = None) -> BTFStore:
    """``btf`` as a store in the conversion cache (made once, reused while the source is the same).

    For a source above the memory budget: the streamed decompositions read the store tile
    by tile. The key comes from :func:`ttcore.btf.cache.make_key` over the source's
    :func:`~ttcore.btf.cache.fingerprint` (or the BTF's name and provenance when it has no
    file) and ``params`` (the crop, step and selections that made ``btf``); stores live in
    ``stores/`` of the project's cache folder.
    """
    from . import cache

    src = Path(source) if source is not None else None
    ident = (cache.fingerprint(src) if src is not None and src.exists()
             else {"name": btf.name, "provenance": _jsonable(btf.provenance)})
    key = cache.make_key("zarr-store", ident, _jsonable(params or {}))
    path = cache.cache_dir("stores") / f"{key}{SUFFIX}"
    store = None
    if is_store(path):
        try:
            store = BTFStore(path)
            if store.shape == btf.shape:
                log.info("cached store %s", path)
            else:
                store = None
        except BTFFormatError as exc:
            log.warning("ignoring unusable cached store %s: %s", path, exc)
    if store is None:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_zarr(btf, path, progress)
        store = BTFStore(path)
    store.label = src.name if src is not None else btf.name  # what the user gave, not the key
    return store
