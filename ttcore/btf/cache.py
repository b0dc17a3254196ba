"""On-disk cache of converted BTF sources (memory-mappable ``.npy`` plus a JSON sidecar).

Decoding 6561 JPEGs takes seconds; opening the cached array takes milliseconds.
Entries live in ``$TTBTF_CACHE_DIR/btf`` (default ``~/.cache/ttbtf/btf``), one
``<key>.npy`` with the ``(X, Y, C, V, L)`` array and one ``<key>.json`` with the
BTF metadata. The key hashes the reader, its parameters (crop, step) and the
source's fingerprint (resolved path, size and modification time; for a folder
the number of files, their total size and the newest modification time), so an
edited or replaced source is converted again.

Entries are written atomically (a temporary file in the cache folder, then a
rename), the array first and the sidecar last: an entry without a valid sidecar,
with a foreign sidecar or with an array that does not match it is ignored and
rebuilt. A failed or cancelled conversion leaves nothing. When the cache folder
cannot be written (or lacks the space) the array is built in memory instead.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from .._validate import check_memory
from . import _cache

__all__ = ["CACHE_ENV", "ArrayBuilder", "cache_dir", "clear_cache", "fingerprint", "lookup",
           "make_key"]

log = logging.getLogger(__name__)

#: Environment variable naming the project's cache folder (see :mod:`ttcore.btf._cache`).
CACHE_ENV = "TTBTF_CACHE_DIR"
_FORMAT = "ttbtf-btf-cache"
_VERSION = 1


def cache_dir() -> Path:
    """The folder holding converted BTFs (not created here): ``btf`` in the project's cache."""
    return _cache.cache_dir() / "btf"


def fingerprint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Identity of a source file or folder: resolved path, size and modification time.

    For a folder, the number of files below it, their total size and the newest
    modification time of any file or sub-folder.
    """
    p = Path(path).resolve()
    st = p.stat()
    if not p.is_dir():
        return {"path": str(p), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    count, size, newest = 0, 0, st.st_mtime_ns
    for dirpath, _dirs, filenames in os.walk(p):
        newest = max(newest, os.stat(dirpath).st_mtime_ns)
        for f in filenames:
            try:
                fs = os.stat(os.path.join(dirpath, f))
            except OSError:  # a dangling link: counted by name only
                count += 1
                continue
            count, size, newest = count + 1, size + fs.st_size, max(newest, fs.st_mtime_ns)
    return {"path": str(p), "files": count, "size": size, "mtime_ns": newest}


def make_key(reader: str, source: dict[str, Any], params: dict[str, Any]) -> str:
    """Cache key for a source read by ``reader`` with ``params`` (JSON-able)."""
    blob = json.dumps({"reader": reader, "source": source, "params": params,
                       "version": _VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:40]


def _paths(key: str) -> tuple[Path, Path]:
    d = cache_dir()
    return d / f"{key}.npy", d / f"{key}.json"


def lookup(key: str) -> tuple[np.ndarray, dict[str, Any]] | None:
    """The cached array (read-only, memory-mapped) and metadata for ``key``, or ``None``.

    A missing, corrupt or foreign entry gives ``None`` (and a logged warning for
    the latter two), so the caller converts the source again.
    """
    npy, side = _paths(key)
    if not (npy.is_file() and side.is_file()):
        return None
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
        if not (isinstance(meta, dict) and meta.get("format") == _FORMAT
                and meta.get("version") == _VERSION and meta.get("key") == key):
            raise ValueError("sidecar is not a ttbtf cache entry for this key")
        arr = _cache.load_npy(npy)
        if arr is None:
            return None  # load_npy said why
        if list(arr.shape) != meta["shape"] or str(arr.dtype) != meta["dtype"]:
            raise ValueError(f"array {arr.shape} {arr.dtype} does not match its sidecar")
    except (OSError, ValueError, KeyError, TypeError, EOFError) as exc:
        log.warning("ignoring unusable cache entry %s: %s", npy, exc)
        return None
    log.info("cache hit %s", npy)
    return arr.view(np.ndarray), meta["metadata"]


class ArrayBuilder:
    """Preallocates the result array of a conversion, in the cache when possible.

    Use as a context manager: fill :attr:`array`, then call :meth:`commit`.
    Leaving the block without committing (an error, a cancellation) deletes the
    partial file.

    Parameters
    ----------
    key
        Cache key, or ``None`` to build in memory without caching.
    shape, dtype
        Of the result.
    what
        Description for memory errors.
    """

    def __init__(self, key: str | None, shape: tuple[int, ...], dtype: Any,
                 what: str = "BTF") -> None:
        self.key = key
        self._tmp: Path | None = None
        nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
        self.array: np.ndarray
        if key is not None:
            try:
                d = cache_dir()
                d.mkdir(parents=True, exist_ok=True)
                free = shutil.disk_usage(d).free
                if free < nbytes + (64 << 20):
                    raise OSError(f"only {free / 2**30:.2f} GiB free, need {nbytes / 2**30:.2f}")
                fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{key}.", suffix=".tmp.npy")
                os.close(fd)
                self._tmp = Path(tmp)
                self.array = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=shape)
                return
            except OSError as exc:
                log.warning("cannot cache in %s (%s); building in memory", cache_dir(), exc)
                self._discard()
                self.key = None
        check_memory(nbytes, what)
        self.array = np.empty(shape, dtype=dtype)

    def commit(self, metadata: dict[str, Any]) -> np.ndarray:
        """Finish: store the entry (if caching) and return the array to use.

        Returns
        -------
        numpy.ndarray
            The read-only memory-mapped cache entry, or the in-memory array.
        """
        if self.key is None or self._tmp is None:
            return self.array
        npy, side = _paths(self.key)
        arr = self.array
        shape, dtype = list(arr.shape), str(arr.dtype)
        if isinstance(arr, np.memmap):
            arr.flush()
        del arr
        self.array = np.empty((0,))  # drop the writable mapping before the rename
        side.unlink(missing_ok=True)
        os.replace(self._tmp, npy)
        self._tmp = None
        entry = {"format": _FORMAT, "version": _VERSION, "key": self.key, "shape": shape,
                 "dtype": dtype, "metadata": metadata}
        fd, tmp = tempfile.mkstemp(dir=side.parent, prefix=f".{self.key}.", suffix=".tmp.json")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(entry, f)
            os.replace(tmp, side)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            npy.unlink(missing_ok=True)
            raise
        found = lookup(self.key)
        if found is None:  # pragma: no cover - only if another process broke the entry
            raise OSError(f"cache entry {npy} vanished right after writing it")
        return found[0]

    def _discard(self) -> None:
        if self._tmp is not None:
            self.array = np.empty((0,))
            self._tmp.unlink(missing_ok=True)
            self._tmp = None

    def __enter__(self) -> ArrayBuilder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._discard()


def clear_cache() -> int:
    """Delete every cached BTF; returns the number of files removed."""
    d = cache_dir()
    n = 0
    if d.is_dir():
        for p in d.iterdir():
            if p.suffix in (".npy", ".json") and p.is_file():
                p.unlink(missing_ok=True)
                n += 1
    return n
